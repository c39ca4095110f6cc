"""UF2 images for the XIAO's bootloader: Microsoft's USB Flashing Format, encoded and decoded.

A UF2 file is a sequence of self-contained 512-byte blocks (github.com/microsoft/uf2,
README "File format"); all fields little-endian 32-bit:

    0   magicStart0  0x0A324655 ("UF2\\n")      16  payloadSize (256 here)
    4   magicStart1  0x9E5D5157                20  blockNo, from 0
    8   flags (0x2000: familyID present)        24  numBlocks in the file
    12  targetAddr (flash address)              28  familyID (SAMD21: 0x68ED2B88)
    32  data[476]: the payload, then zeros      508 magicEnd    0x0AB16F30

The XIAO's UF2 bootloader (Seeed's uf2-samdx1) writes a block only when its payload is 256
bytes at a 256-aligned address at or above 0x2000 (its own 8 KiB come first; boards.txt
`upload.offset=0x2000`) and below the end of the 256 KiB flash, and starts the sketch from the
vector table at 0x2000: `check_xiao` checks all of it before a file is flashed.

The format has no checksum over the payload: a decoder can refuse a block whose magic numbers,
flags, size, address, numbering, family or zero padding are wrong (all are checked here), not a
flipped bit in the 256 bytes it carries. bossac's `-v` reads the flash back; a copy to the
bootloader's drive cannot be verified.

`python -m inchworm_lab.board.uf2 IMAGE.bin OUT.uf2 --base 0x2000` is what `make -C firmware
uf2` runs (standard library only, so the Makefile needs no installed package).
"""

from __future__ import annotations

import argparse
import struct
import sys
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import InchwormError

MAGIC_START0 = 0x0A324655
MAGIC_START1 = 0x9E5D5157
MAGIC_END = 0x0AB16F30
FLAG_NOT_MAIN_FLASH = 0x00000001
FLAG_FILE_CONTAINER = 0x00001000
FLAG_FAMILY_ID = 0x00002000
FLAG_MD5 = 0x00004000
FLAG_EXTENSION_TAGS = 0x00008000
KNOWN_FLAGS = (FLAG_NOT_MAIN_FLASH | FLAG_FILE_CONTAINER | FLAG_FAMILY_ID | FLAG_MD5
               | FLAG_EXTENSION_TAGS)
#: microsoft/uf2 utils/uf2families.json: "Microchip (Atmel) SAMD21"
FAMILY_SAMD21 = 0x68ED2B88
FAMILY_NAMES = {FAMILY_SAMD21: "SAMD21", 0x55114460: "SAMD51", 0x1851780A: "SAML21",
                0xE48BFF56: "RP2040", 0xADA52840: "NRF52840", 0x1B57745F: "NRF52"}
BLOCK_SIZE = 512
DATA_SIZE = 476
PAYLOAD_SIZE = 256
_HEADER = struct.Struct("<8I")
_END = struct.Struct("<I")

#: the XIAO SAMD21: the sketch starts after the 8 KiB bootloader; 256 KiB of flash
XIAO_APP_START = 0x2000
XIAO_FLASH_END = 0x40000


class Uf2Error(InchwormError, ValueError):
    """Not a UF2 file, a corrupted block, or an image the board cannot take."""


def family_name(family_id: int) -> str:
    return FAMILY_NAMES.get(family_id, f"0x{family_id:08X}")


@dataclass(frozen=True)
class Uf2Block:
    """One decoded 512-byte block."""

    flags: int
    target_addr: int
    payload: bytes
    block_no: int
    num_blocks: int
    family_id: int | None  # None when the familyID flag is not set


@dataclass(frozen=True)
class Uf2Image:
    """What a UF2 file writes to flash: `(address, bytes)` runs in address order (adjacent
    blocks merged), the family, and the file's blocks."""

    runs: tuple[tuple[int, bytes], ...]
    family_id: int | None
    blocks: tuple[Uf2Block, ...] = field(repr=False)

    @property
    def num_blocks(self) -> int:
        return len(self.blocks)

    @property
    def start_addr(self) -> int:
        return self.runs[0][0]

    @property
    def end_addr(self) -> int:
        """One past the last byte written."""
        addr, data = self.runs[-1]
        return addr + len(data)

    @property
    def size(self) -> int:
        """Bytes written (the gaps between runs not counted)."""
        return sum(len(d) for _, d in self.runs)

    def contiguous(self, fill: int = 0xFF) -> bytes:
        """The image as one binary from `start_addr` (for bossac); gaps filled with `fill`
        (0xFF: erased flash)."""
        out = bytearray([fill]) * (self.end_addr - self.start_addr)
        for addr, data in self.runs:
            out[addr - self.start_addr:addr - self.start_addr + len(data)] = data
        return bytes(out)


def encode(data: bytes, base_addr: int = XIAO_APP_START, family_id: int | None = FAMILY_SAMD21,
           payload_size: int = PAYLOAD_SIZE) -> bytes:
    """`data` (a flat binary that starts at `base_addr`) as UF2 blocks of `payload_size`
    bytes each, the last one padded with zeros, as microsoft/uf2's uf2conv.py writes them."""
    if not data:
        raise Uf2Error("nothing to encode: the image is empty")
    if not 4 <= payload_size <= DATA_SIZE or payload_size % 4:
        raise Uf2Error(f"payload size {payload_size}: must be a multiple of 4 in 4..{DATA_SIZE}")
    if base_addr < 0 or base_addr % 4:
        raise Uf2Error(f"base address 0x{base_addr:X}: must be 4-byte aligned")
    n = -(-len(data) // payload_size)
    if base_addr + n * payload_size > 1 << 32:
        raise Uf2Error(f"the image of {len(data)} bytes at 0x{base_addr:X} passes 4 GiB")
    flags = FLAG_FAMILY_ID if family_id is not None else 0
    out = bytearray()
    for i in range(n):
        chunk = data[i * payload_size:(i + 1) * payload_size].ljust(payload_size, b"\0")
        out += _HEADER.pack(MAGIC_START0, MAGIC_START1, flags, base_addr + i * payload_size,
                            payload_size, i, n, family_id or 0)
        out += chunk.ljust(DATA_SIZE, b"\0")
        out += _END.pack(MAGIC_END)
    return bytes(out)


def decode_block(block: bytes, index: int = 0) -> Uf2Block:
    """One 512-byte block, checked field by field; `index` is its place in the file (for the
    message)."""
    where = f"UF2 block {index} (byte {index * BLOCK_SIZE})"
    if len(block) != BLOCK_SIZE:
        raise Uf2Error(f"{where}: {len(block)} bytes, not {BLOCK_SIZE}: the file is cut short")
    m0, m1, flags, addr, size, block_no, num_blocks, fam = _HEADER.unpack_from(block)
    (m_end,) = _END.unpack_from(block, BLOCK_SIZE - 4)
    if (m0, m1, m_end) != (MAGIC_START0, MAGIC_START1, MAGIC_END):
        raise Uf2Error(f"{where}: bad magic numbers (0x{m0:08X} 0x{m1:08X} ... 0x{m_end:08X}): "
                       "not a UF2 file, or a corrupted block")
    if flags & ~KNOWN_FLAGS:
        raise Uf2Error(f"{where}: unknown flags 0x{flags & ~KNOWN_FLAGS:08X}: a corrupted block")
    if flags & FLAG_FILE_CONTAINER:
        raise Uf2Error(f"{where}: a file container block, not a flash image")
    if not 0 < size <= DATA_SIZE or size % 4 or addr % 4:
        raise Uf2Error(f"{where}: payload of {size} bytes at 0x{addr:08X}: sizes and addresses "
                       f"must be 4-byte aligned, 4..{DATA_SIZE} bytes")
    if addr + size > 1 << 32:
        raise Uf2Error(f"{where}: payload at 0x{addr:08X} passes 4 GiB")
    if not block_no < num_blocks:
        raise Uf2Error(f"{where}: says it is block {block_no} of {num_blocks}")
    data = block[32:32 + DATA_SIZE]
    # the spec pads the payload with zeros; MD5 and extension tags live in the padding
    if not flags & (FLAG_MD5 | FLAG_EXTENSION_TAGS) and any(data[size:]):
        raise Uf2Error(f"{where}: bytes after its {size}-byte payload are not zero: a "
                       "corrupted block")
    return Uf2Block(flags, addr, bytes(data[:size]), block_no, num_blocks,
                    fam if flags & FLAG_FAMILY_ID else None)


def decode_blocks(uf2: bytes) -> list[Uf2Block]:
    """Every block of a UF2 file, in file order, each checked; the file must be whole: block
    numbers 0..n-1 in order and every block saying n."""
    if not uf2:
        raise Uf2Error("empty file: not a UF2 image")
    if len(uf2) % BLOCK_SIZE:
        raise Uf2Error(f"{len(uf2)} bytes is not a whole number of {BLOCK_SIZE}-byte UF2 "
                       "blocks: the file is cut short or not a UF2 file")
    blocks = [decode_block(uf2[i:i + BLOCK_SIZE], i // BLOCK_SIZE)
              for i in range(0, len(uf2), BLOCK_SIZE)]
    n = len(blocks)
    for i, b in enumerate(blocks):
        if b.num_blocks != n or b.block_no != i:
            raise Uf2Error(f"UF2 block {i} (byte {i * BLOCK_SIZE}) says it is block {b.block_no} "
                           f"of {b.num_blocks}, but the file holds {n} blocks: blocks are "
                           "missing, repeated or out of order")
    return blocks


def decode(uf2: bytes) -> Uf2Image:
    """The flash image a UF2 file writes: every block checked, one family throughout, no two
    blocks writing the same byte. Blocks flagged "not main flash" are left out."""
    blocks = decode_blocks(uf2)
    families = {b.family_id for b in blocks}
    if len(families) > 1:
        raise Uf2Error("the file mixes families ("
                       + ", ".join("none" if f is None else family_name(f)
                                   for f in sorted(families, key=lambda f: f or 0))
                       + "): one image per file here")
    flash = sorted((b for b in blocks if not b.flags & FLAG_NOT_MAIN_FLASH),
                   key=lambda b: b.target_addr)
    if not flash:
        raise Uf2Error("every block is flagged 'not main flash': nothing to write")
    runs: list[tuple[int, bytearray]] = []
    for b in flash:
        if runs:
            addr, data = runs[-1]
            end = addr + len(data)
            if b.target_addr < end:
                raise Uf2Error(f"UF2 block {b.block_no} writes 0x{b.target_addr:08X}, which an "
                               "earlier block already writes: a corrupted file")
            if b.target_addr == end:
                data += b.payload
                continue
        runs.append((b.target_addr, bytearray(b.payload)))
    return Uf2Image(tuple((a, bytes(d)) for a, d in runs), families.pop(), tuple(blocks))


def check_xiao(image: Uf2Image) -> Uf2Image:
    """Refuse an image the XIAO's bootloader would skip or that is not for it: another family,
    payloads other than 256 bytes, a start other than 0x2000, an end past 0x40000; and anything
    but the layout a SAMD21 image has (uf2conv.py's and `encode`'s): every block flagged
    "family id" only, block n at start + 256 n. With `decode`'s checks this refuses a change to
    any byte of a block outside its payload."""
    if image.family_id != FAMILY_SAMD21:
        got = ("no family id" if image.family_id is None
               else f"family {family_name(image.family_id)}")
        raise Uf2Error(f"the UF2 image has {got}, not SAMD21 (0x{FAMILY_SAMD21:08X}): it is not "
                       "for the XIAO SAMD21")
    first = image.blocks[0].target_addr
    for b in image.blocks:
        where = f"UF2 block {b.block_no}"
        if b.flags != FLAG_FAMILY_ID:
            raise Uf2Error(f"{where}: flags 0x{b.flags:08X}, not 0x{FLAG_FAMILY_ID:08X} (family id "
                           "only): a corrupted block, or not an image for the XIAO")
        if len(b.payload) != PAYLOAD_SIZE:
            raise Uf2Error(f"{where}: a payload of {len(b.payload)} bytes; the XIAO's bootloader "
                           f"writes only {PAYLOAD_SIZE}-byte blocks")
        if first % PAYLOAD_SIZE or b.target_addr != first + PAYLOAD_SIZE * b.block_no:
            raise Uf2Error(f"{where}: writes 0x{b.target_addr:08X}, not 0x"
                           f"{first + PAYLOAD_SIZE * b.block_no:08X}: the blocks of a XIAO image "
                           f"follow each other on {PAYLOAD_SIZE}-byte flash rows")
    # the bootloader starts the sketch from the vector table at 0x2000
    if image.start_addr != XIAO_APP_START or image.end_addr > XIAO_FLASH_END:
        raise Uf2Error(f"the image spans 0x{image.start_addr:05X}..0x{image.end_addr:05X}; a "
                       f"XIAO sketch starts at 0x{XIAO_APP_START:05X} (after the bootloader's "
                       f"8 KiB) and ends by 0x{XIAO_FLASH_END:05X}: build it with `make -C "
                       "firmware uf2`")
    return image


def load_xiao_uf2(path: Path) -> tuple[bytes, Uf2Image]:
    """A UF2 file from disk: its bytes (read once), decoded and checked for the XIAO."""
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise Uf2Error(f"{path}: {exc.strerror or exc}") from None
    try:
        return raw, check_xiao(decode(raw))
    except Uf2Error as exc:
        raise Uf2Error(f"{path}: {exc}") from None


def read_xiao_image(path: Path) -> Uf2Image:
    """A UF2 file from disk, decoded and checked for the XIAO."""
    return load_xiao_uf2(path)[1]


def _int(text: str) -> int:
    return int(text, 0)


def main(argv: list[str] | None = None) -> int:
    """The Makefile's converter: a flat binary to UF2 (prints one line)."""
    ap = argparse.ArgumentParser(prog="python -m inchworm_lab.board.uf2",
                                 description="a flat binary (objcopy -O binary) to UF2")
    ap.add_argument("binary", type=Path)
    ap.add_argument("output", type=Path)
    ap.add_argument("--base", type=_int, default=XIAO_APP_START,
                    help="flash address of the binary's first byte (default 0x2000)")
    ap.add_argument("--family", type=_int, default=FAMILY_SAMD21,
                    help="UF2 family id (default 0x68ED2B88, SAMD21)")
    args = ap.parse_args(argv)
    try:
        binary = args.binary.read_bytes()
        uf2 = encode(binary, args.base, args.family)
        image = decode(uf2)
        if args.family == FAMILY_SAMD21:
            check_xiao(image)
        args.output.write_bytes(uf2)
    except (OSError, Uf2Error) as exc:
        print(f"{ap.prog}: error: {exc}", file=sys.stderr)
        return 2
    print(f"{args.output}: {len(binary)} bytes at 0x{image.start_addr:05X}..0x"
          f"{image.start_addr + len(binary):05X} in {image.num_blocks} UF2 blocks of "
          f"{PAYLOAD_SIZE}, family {family_name(args.family)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
