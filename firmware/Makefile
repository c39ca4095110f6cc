# make test : the portable core and its unit tests on the host (warnings are errors, ASan+UBSan),
#             and the real sketch on a pin-level model of the XIAO (test/xiao_model)
# make fil  : the core on a pseudo-terminal (firmware in the loop for the driver tests)
# make size : the core cross-compiled for the XIAO's Cortex-M0+, flash/RAM against its limits
# make xiao : the sketch compiled and linked with the board's real Arduino core (vendored in
#             ../../shared/vendor/seeed-xiao-samd21, flags from its boards.txt and platform.txt)
CXX ?= g++
ARM_CXX ?= arm-none-eabi-g++
ARM_SIZE ?= arm-none-eabi-size
BUILD := build
CORE := core/protocol.cpp core/waveform.cpp core/board.cpp
# the build hash in HELLO_ACK: the first 32 bits of the SHA-256 of the sources, in name order
# (the host computes the same from its checkout: inchworm_lab/board/protocol.py)
HASHED := $(sort $(wildcard core/*.cpp core/*.h)) inchworm/inchworm.ino
BUILD_HASH := 0x$(shell cat $(HASHED) | sha256sum | cut -c1-8)
HASH_DEF := -DIW_BUILD_HASH=$(BUILD_HASH)
WARN := -Wall -Wextra -Werror -Wshadow
FUZZ_FRAMES ?= 1000000
# XIAO SAMD21: 256 KB flash of which the UF2 bootloader keeps 8 KB; 32 KB RAM
FLASH_LIMIT := 253952
RAM_LIMIT := 32768

.PHONY: test size fil clean xiao

fil: $(BUILD)/fil

$(BUILD)/fil: $(CORE) core/*.h fil/main.cpp $(HASHED) | $(BUILD)
	$(CXX) -std=c++17 -O2 $(WARN) $(HASH_DEF) $(CORE) fil/main.cpp -o $@

test: $(BUILD)/test_core $(BUILD)/test_xiao
	./$(BUILD)/test_core test/protocol_vectors.txt $(FUZZ_FRAMES)
	./$(BUILD)/test_xiao

# the real sketch (inchworm/inchworm.ino) on a pin-level model of the XIAO (test/xiao_model)
$(BUILD)/test_xiao: $(CORE) core/*.h inchworm/inchworm.ino test/test_xiao.cpp \
		test/xiao_model/Arduino.h test/xiao_model/xiao_model.cpp | $(BUILD)
	$(CXX) -std=c++17 -O1 -g $(WARN) $(HASH_DEF) -fsanitize=address,undefined \
		-fno-sanitize-recover=all -Itest/xiao_model -Icore $(CORE) test/xiao_model/xiao_model.cpp \
		test/test_xiao.cpp -o $@

$(BUILD)/test_core: $(CORE) core/*.h test/test_core.cpp $(HASHED) | $(BUILD)
	$(CXX) -std=c++17 -O1 -g $(WARN) $(HASH_DEF) -fsanitize=address,undefined \
		-fno-sanitize-recover=all $(CORE) test/test_core.cpp -o $@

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

# -- the XIAO build against the vendored Seeed core ---------------------------------------------
XIAO_CORE ?= $(abspath ../../shared/vendor/seeed-xiao-samd21)
ARM_CC ?= arm-none-eabi-gcc
XB := $(BUILD)/xiao
# boards.txt seeed_XIAO_m0.build.* and platform.txt compiler.* (Arduino USB stack, no TinyUSB)
XIAO_DEFS := -DF_CPU=48000000L -DARDUINO=10819 -DARDUINO_SEEED_XIAO_M0 -DARDUINO_ARCH_SAMD \
	-DARDUINO_SAMD_ZERO -D__SAMD21__ -D__SAMD21G18A__ -DARM_MATH_CM0PLUS -DSEEED_XIAO_M0 \
	-DUSB_VID=0x2886 -DUSB_PID=0x802F -DUSBCON -DUSB_CONFIG_POWER=100 \
	'-DUSB_MANUFACTURER="Seeed"' '-DUSB_PRODUCT="Seeed XIAO M0"'
XIAO_INC := -I$(XIAO_CORE)/cmsis/CMSIS/Core/Include \
	-I$(XIAO_CORE)/cmsis-atmel/CMSIS-Atmel/CMSIS/Device/ATMEL \
	-I$(XIAO_CORE)/cores/arduino -I$(XIAO_CORE)/variants/XIAO_m0
XIAO_COMMON := -mcpu=cortex-m0plus -mthumb -Os -ffunction-sections -fdata-sections -nostdlib \
	--param max-inline-insns-single=500 $(XIAO_DEFS)
XIAO_CFLAGS := $(XIAO_COMMON) $(XIAO_INC) -std=gnu11 -w
XIAO_CXXFLAGS := $(XIAO_COMMON) $(XIAO_INC) -std=gnu++14 -fno-threadsafe-statics -fno-rtti \
	-fno-exceptions -w
# our code: C++17 and our own warnings (the vendored headers as system headers)
XIAO_OURFLAGS := $(XIAO_COMMON) $(subst -I,-isystem ,$(XIAO_INC)) -std=gnu++17 \
	-fno-threadsafe-statics -fno-rtti -fno-exceptions $(WARN) $(HASH_DEF) -Icore
# math_helper.c needs CMSIS-DSP, which the vendored core leaves out (see its README)
XIAO_SRC := $(filter-out %/math_helper.c,$(shell find $(XIAO_CORE)/cores/arduino \
	$(XIAO_CORE)/variants/XIAO_m0 -name '*.c' -o -name '*.cpp' -o -name '*.S' 2>/dev/null))
XIAO_OBJ := $(patsubst $(XIAO_CORE)/%,$(XB)/vendor/%.o,$(XIAO_SRC))
OUR_OBJ := $(patsubst core/%.cpp,$(XB)/core/%.o,$(CORE)) $(XB)/inchworm.ino.o
# platform.txt compiler.ldflags, as the IDE links: newlib-nano's float printf/scanf are kept
# (`-u _printf_float -u _scanf_float`), which is most of the image's size
XIAO_LDFLAGS := -Wl,--cref -Wl,--check-sections -Wl,--gc-sections \
	-Wl,--unresolved-symbols=report-all -Wl,--warn-common -Wl,--warn-section-align \
	-u _printf_float -u _scanf_float -Wl,--wrap,_write -u __wrap__write

xiao: $(XB)/inchworm.elf
	@arm-none-eabi-size $<
	@arm-none-eabi-size $< | awk -v fl=$(FLASH_LIMIT) -v rl=$(RAM_LIMIT) 'NR==2 { \
		flash=$$1+$$2; ram=$$2+$$3; \
		printf "XIAO build (vendored Seeed core): flash %d of %d bytes (%.1f%%), RAM %d of %d bytes (%.1f%%)\n", \
			flash, fl, 100*flash/fl, ram, rl, 100*ram/rl }'

$(XB)/inchworm.elf: $(XIAO_OBJ) $(OUR_OBJ) Makefile
	@test -d $(XIAO_CORE)/cores/arduino || { echo "no Seeed core at $(XIAO_CORE)"; exit 1; }
	$(ARM_CXX) -mcpu=cortex-m0plus -mthumb -Os -Wl,--gc-sections --specs=nano.specs \
		--specs=nosys.specs -T$(XIAO_CORE)/variants/XIAO_m0/linker_scripts/gcc/flash_with_bootloader.ld \
		$(XIAO_LDFLAGS) -Wl,-Map,$(XB)/inchworm.map \
		-Wl,--start-group $(filter %.o,$^) -lm -Wl,--end-group -o $@

$(XB)/vendor/%.c.o: $(XIAO_CORE)/%.c
	@mkdir -p $(dir $@)
	$(ARM_CC) $(XIAO_CFLAGS) -c $< -o $@

$(XB)/vendor/%.cpp.o: $(XIAO_CORE)/%.cpp
	@mkdir -p $(dir $@)
	$(ARM_CXX) $(XIAO_CXXFLAGS) -c $< -o $@

$(XB)/vendor/%.S.o: $(XIAO_CORE)/%.S
	@mkdir -p $(dir $@)
	$(ARM_CC) -mcpu=cortex-m0plus -mthumb -x assembler-with-cpp $(XIAO_DEFS) $(XIAO_INC) -c $< -o $@

$(XB)/core/%.o: core/%.cpp core/*.h $(HASHED)
	@mkdir -p $(dir $@)
	$(ARM_CXX) $(XIAO_OURFLAGS) -c $< -o $@

$(XB)/inchworm.ino.o: inchworm/inchworm.ino core/*.h
	@mkdir -p $(dir $@)
	$(ARM_CXX) $(XIAO_OURFLAGS) -x c++ -include Arduino.h -c $< -o $@

# -- make uf2: the XIAO image for its UF2 bootloader ---------------------------------------------
# The IDE's inchworm.bin (platform.txt recipe.objcopy.bin.pattern: objcopy -O binary of the xiao
# ELF, which starts at 0x2000 after the bootloader's 8 KiB, boards.txt upload.offset) as UF2
# blocks of 256 bytes for the SAMD21 family (microsoft/uf2), by inchworm_lab/board/uf2.py (the
# standard library only: the package need not be installed). `inchworm-lab board flash` writes
# it; or copy it onto the bootloader's drive.
ARM_OBJCOPY ?= arm-none-eabi-objcopy
PYTHON ?= python3
UF2_BASE := 0x2000
UF2_FAMILY := 0x68ED2B88

.PHONY: uf2
uf2: xiao $(XB)/inchworm.uf2

$(XB)/inchworm.bin: $(XB)/inchworm.elf
	$(ARM_OBJCOPY) -O binary $< $@

$(XB)/inchworm.uf2: $(XB)/inchworm.bin ../inchworm_lab/board/uf2.py
	PYTHONPATH=$(abspath ..) $(PYTHON) -m inchworm_lab.board.uf2 $< $@ --base $(UF2_BASE) \
		--family $(UF2_FAMILY)
