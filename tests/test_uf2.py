"""UF2 images (inchworm_lab/board/uf2.py) and `make -C firmware uf2`: the blocks decode back to
the ELF's loadable bytes at 0x2000; any damage outside a payload is refused."""

import shutil
import struct
import subprocess
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from inchworm_lab.board import uf2
from inchworm_lab.board.uf2 import (
    FAMILY_SAMD21,
    Uf2Error,
    check_xiao,
    decode,
    decode_blocks,
    encode,
    read_xiao_image,
)

FIRMWARE = Path(__file__).resolve().parents[1] / "firmware"
XIAO_CORE = Path(__file__).resolve().parents[2] / "shared" / "vendor" / "seeed-xiao-samd21"

images = st.binary(min_size=1, max_size=3000)


# -- the format ----------------------------------------------------------------------------------
def test_a_block_is_laid_out_as_microsofts_spec_says():
    data = bytes(range(256)) + b"\x01\x02\x03"
    raw = encode(data, 0x2000, FAMILY_SAMD21)
    assert len(raw) == 2 * 512
    for i in range(2):
        block = raw[512 * i:512 * (i + 1)]
        words = struct.unpack_from("<8I", block)
        assert words == (0x0A324655, 0x9E5D5157, 0x00002000, 0x2000 + 256 * i, 256, i, 2,
                         0x68ED2B88)
        assert block[:4] == b"UF2\n"
        assert struct.unpack_from("<I", block, 508) == (0x0AB16F30,)
        assert not any(block[32 + 256:508])  # data[476] padded with zeros after the payload
    assert raw[32:32 + 256] == data[:256]
    assert raw[512 + 32:512 + 32 + 3] == data[256:] and not any(raw[512 + 35:512 + 288])


@settings(max_examples=200, deadline=None)
@given(data=images, base=st.integers(0, 0x3000).map(lambda k: 4 * k),
       payload=st.integers(1, 119).map(lambda k: 4 * k),
       family=st.one_of(st.none(), st.integers(0, 2**32 - 1)))
def test_encode_decode_round_trip(data, base, payload, family):
    raw = encode(data, base, family, payload)
    n = -(-len(data) // payload)
    assert len(raw) == 512 * n
    image = decode(raw)
    assert image.family_id == family and image.num_blocks == n
    assert image.start_addr == base and len(image.runs) == 1
    assert image.contiguous() == data + bytes(n * payload - len(data))  # zero-padded last block
    blocks = decode_blocks(raw)
    assert [b.block_no for b in blocks] == list(range(n))
    assert all(b.target_addr == base + payload * b.block_no for b in blocks)


@settings(max_examples=100, deadline=None)
@given(data=images, rows=st.integers(-32, 900))
def test_only_images_at_0x2000_pass_the_xiao_check(data, rows):
    base = 0x2000 + 256 * rows
    image = decode(encode(data, base))
    if rows:  # the bootloader starts the sketch from the vector table at 0x2000
        with pytest.raises(Uf2Error, match="a XIAO sketch starts at 0x02000"):
            check_xiao(image)
    else:
        assert check_xiao(image).contiguous()[:len(data)] == data


def _at(raw: bytes, block: int, addr: int) -> bytes:
    """`raw` with block `block`'s target address set to `addr`; the block alone."""
    out = bytearray(raw[512 * block:512 * (block + 1)])
    struct.pack_into("<I", out, 12, addr)
    return bytes(out)


def _damage(raw: bytes, block: int, offset: int, mask: int) -> bytes:
    out = bytearray(raw)
    out[512 * block + offset] ^= mask
    return bytes(out)


@settings(max_examples=300, deadline=None)
@given(data=st.binary(min_size=1, max_size=1500), st_block=st.data(),
       offset=st.one_of(st.integers(0, 31), st.integers(32 + 256, 511)),
       mask=st.integers(1, 255))
def test_any_damage_outside_a_payload_is_refused(data, st_block, offset, mask):
    raw = encode(data)
    block = st_block.draw(st.integers(0, len(raw) // 512 - 1), label="block")
    bad = _damage(raw, block, offset, mask)
    with pytest.raises(Uf2Error, match=r"UF2|block|famil|payload|0x") as err:
        check_xiao(decode(bad))
    message = str(err.value)
    assert "\n" not in message and len(message) < 300


def test_each_kind_of_damage_has_its_own_message():
    raw = encode(bytes(range(256)) * 3)
    cases = {
        "bad magic numbers": _damage(raw, 1, 0, 0x01),
        "bad magic numbers (0x0A324655 0x9E5D5157 ... 0x0AB16F31)": _damage(raw, 2, 508, 0x01),
        "unknown flags": _damage(raw, 0, 10, 0x10),           # flag bit 0x100000
        "a file container block": _damage(raw, 0, 9, 0x10),   # 0x1000
        "is not a whole number of 512-byte": raw[:-1],
        "says it is block 1 of 3, but the file holds 2": raw[512:],
        "says it is block 0 of 3, but the file holds 4": raw[:1024] + raw[512:],
        "says it is block 2 of 3, but the file holds 3": raw[:512] + raw[1024:] + raw[512:1024],
        "are not zero": _damage(raw, 1, 400, 0x80),
        "not SAMD21": encode(bytes(300), family_id=0x55114460),
        "has no family id": encode(bytes(300), family_id=None),
        "a XIAO sketch starts at 0x02000": encode(bytes(300), base_addr=0x1F00),
        "a payload of 128 bytes": encode(bytes(300), payload_size=128),
        "follow each other": encode(bytes(300), payload_size=256)[:512] + _at(
            encode(bytes(300)), 1, 0x2200),
    }
    for needle, bad in cases.items():
        with pytest.raises(Uf2Error) as err:
            check_xiao(decode(bad))
        assert needle in str(err.value), (needle, str(err.value))
    with pytest.raises(Uf2Error, match="passes the end|0x40000"):
        check_xiao(decode(encode(bytes(0x40000 - 0x2000 + 1))))
    with pytest.raises(Uf2Error, match="empty"):
        decode(b"")


def test_payload_damage_is_not_detectable_and_the_docs_say_so():
    """UF2 carries no checksum over the payload: a flipped payload bit decodes (bossac -v is
    the check). Stated here so that nobody believes the decoder catches it."""
    raw = encode(bytes(300))
    assert check_xiao(decode(_damage(raw, 0, 40, 0x01))).contiguous()[8] == 0x01
    assert "no checksum" in uf2.__doc__


def test_a_file_from_disk_names_itself_in_errors(tmp_path):
    f = tmp_path / "fw.uf2"
    f.write_bytes(b"not a uf2 at all")
    with pytest.raises(Uf2Error, match=r"fw\.uf2: 16 bytes is not a whole number"):
        read_xiao_image(f)
    with pytest.raises(Uf2Error, match="missing.uf2"):
        read_xiao_image(tmp_path / "missing.uf2")


def test_the_converter_entry_point(tmp_path, capsys):
    binary = tmp_path / "a.bin"
    binary.write_bytes(bytes(range(256)) * 2 + b"xyz")
    assert uf2.main([str(binary), str(tmp_path / "a.uf2")]) == 0
    assert "515 bytes at 0x02000..0x02203 in 3 UF2 blocks of 256, family SAMD21" in (
        capsys.readouterr().out)
    assert read_xiao_image(tmp_path / "a.uf2").contiguous()[:515] == binary.read_bytes()
    assert uf2.main([str(binary), str(tmp_path / "b.uf2"), "--base", "0x1000"]) == 2
    assert "0x01000..0x01300" in capsys.readouterr().err
    assert not (tmp_path / "b.uf2").exists()


# -- make -C firmware uf2 -------------------------------------------------------------------------
def _elf_load_segments(path: Path) -> list[tuple[int, bytes]]:
    """(load address, bytes) of the ELF's PT_LOAD segments with file contents: what a
    programmer writes to flash. Read here directly from the ELF32 headers, independent of both
    objcopy and the converter."""
    raw = path.read_bytes()
    assert raw[:4] == b"\x7fELF" and raw[4] == 1 and raw[5] == 1  # 32-bit, little-endian
    (phoff,) = struct.unpack_from("<I", raw, 28)
    phentsize, phnum = struct.unpack_from("<HH", raw, 42)
    out = []
    for i in range(phnum):
        p_type, offset, _vaddr, paddr, filesz, *_ = struct.unpack_from("<8I", raw,
                                                                       phoff + i * phentsize)
        if p_type == 1 and filesz:
            out.append((paddr, raw[offset:offset + filesz]))
    return sorted(out)


@pytest.fixture(scope="module")
def xiao_build():
    for tool in ("make", "arm-none-eabi-g++", "arm-none-eabi-objcopy", "arm-none-eabi-nm"):
        if shutil.which(tool) is None:
            pytest.skip(f"{tool} not installed: the XIAO build is unavailable")
    if not (XIAO_CORE / "cores" / "arduino").is_dir():
        pytest.skip("the vendored Seeed core (../shared/vendor) is not here")
    subprocess.run(["make", "-s", "-C", str(FIRMWARE), "uf2"], check=True,
                   capture_output=True)
    return FIRMWARE / "build" / "xiao"


def test_make_uf2_decodes_back_to_the_elfs_bytes_at_0x2000(xiao_build):
    image = read_xiao_image(xiao_build / "inchworm.uf2")
    segments = _elf_load_segments(xiao_build / "inchworm.elf")
    assert segments[0][0] == 0x2000 == image.start_addr
    flat = image.contiguous()
    end = max(a + len(d) for a, d in segments)
    for addr, data in segments:  # .text + .ARM.exidx, then .data's load image
        assert flat[addr - 0x2000:addr - 0x2000 + len(data)] == data, hex(addr)
    assert image.end_addr - end < 256 and not any(flat[end - 0x2000:])  # the last row's pad
    # the same bytes as the IDE's inchworm.bin (objcopy -O binary)
    bin_ = (xiao_build / "inchworm.bin").read_bytes()
    assert flat[:len(bin_)] == bin_ and len(bin_) == end - 0x2000
    # the vector table at 0x2000, where the bootloader jumps: stack top in RAM, reset handler
    # a Thumb address inside the image
    sp, reset = struct.unpack_from("<II", flat)
    assert 0x20000000 < sp <= 0x20008000 and reset & 1 and 0x2000 < reset < image.end_addr


def test_the_xiao_links_with_the_ides_float_printf_and_scanf(xiao_build):
    """platform.txt's compiler.ldflags: -u _printf_float -u _scanf_float."""
    nm = subprocess.run(["arm-none-eabi-nm", str(xiao_build / "inchworm.elf")], check=True,
                        capture_output=True, text=True).stdout
    names = {line.split()[-1] for line in nm.splitlines() if line.strip()}
    assert {"_printf_float", "_scanf_float"} <= names
