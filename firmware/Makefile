# make test : the portable core and its unit tests on the host (warnings are errors, ASan+UBSan)
# make fil  : the core on a pseudo-terminal (firmware in the loop for the driver tests)
# make size : the core cross-compiled for the XIAO's Cortex-M0+, flash/RAM against its limits
CXX ?= g++
ARM_CXX ?= arm-none-eabi-g++
ARM_SIZE ?= arm-none-eabi-size
BUILD := build
CORE := core/protocol.cpp core/waveform.cpp core/board.cpp
WARN := -Wall -Wextra -Werror -Wshadow
FUZZ_FRAMES ?= 1000000
# XIAO SAMD21: 256 KB flash of which the UF2 bootloader keeps 8 KB; 32 KB RAM
FLASH_LIMIT := 253952
RAM_LIMIT := 32768

.PHONY: test size fil clean

fil: $(BUILD)/fil

$(BUILD)/fil: $(CORE) core/*.h fil/main.cpp | $(BUILD)
	$(CXX) -std=c++17 -O2 $(WARN) $(CORE) fil/main.cpp -o $@

test: $(BUILD)/test_core
	./$(BUILD)/test_core test/protocol_vectors.txt $(FUZZ_FRAMES)

$(BUILD)/test_core: $(CORE) core/*.h test/test_core.cpp | $(BUILD)
	$(CXX) -std=c++17 -O1 -g $(WARN) -fsanitize=address,undefined -fno-sanitize-recover=all \
		$(CORE) test/test_core.cpp -o $@

$(BUILD)/firmware.elf: $(CORE) core/*.h size/main_stub.cpp | $(BUILD)
	$(ARM_CXX) -std=c++17 -mcpu=cortex-m0plus -mthumb -Os -fno-exceptions -fno-rtti \
		-ffunction-sections -fdata-sections $(WARN) --specs=nano.specs --specs=nosys.specs \
		-Wl,--gc-sections $(CORE) size/main_stub.cpp -o $@

size: $(BUILD)/firmware.elf
	@$(ARM_SIZE) $<
	@$(ARM_SIZE) $< | awk -v fl=$(FLASH_LIMIT) -v rl=$(RAM_LIMIT) 'NR==2 { \
		flash=$$1+$$2; ram=$$2+$$3; \
		printf "flash %d of %d bytes (%.1f%%), RAM %d of %d bytes (%.1f%%)\n", \
			flash, fl, 100*flash/fl, ram, rl, 100*ram/rl; \
		if (flash > fl/2 || ram > rl/2) { print "over half of the XIAO: too little room"; exit 1 } }'

$(BUILD):
	mkdir -p $@

clean:
	rm -rf $(BUILD)

# copy the portable core next to the sketch for the Arduino IDE / arduino-cli
.PHONY: sketch
sketch:
	cp core/*.h core/*.cpp inchworm/
