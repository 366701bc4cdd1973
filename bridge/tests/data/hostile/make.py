"""Writes the hand-made hostile inputs beside this file (python3 make.py, from anywhere).

Each file is one way a log or a text can be hostile; bridge/src/hostile_input.rs gives each to
every reader and checks the error it must give. MCAP records: opcode (u8), length (u64 LE),
body; strings are a u32 LE length and bytes.
"""
import pathlib
import struct

HERE = pathlib.Path(__file__).resolve().parent
SMALL = (HERE / ".." / "small.mcap").read_bytes()
MAGIC = b"\x89MCAP0\r\n"


def string(s: bytes) -> bytes:
    return struct.pack("<I", len(s)) + s


def record(opcode: int, body: bytes, length: int | None = None) -> bytes:
    return struct.pack("<BQ", opcode, len(body) if length is None else length) + body


HEADER = record(0x01, string(b"ros2") + string(b"hostile"))


def chunk(records: bytes, uncompressed_size: int | None = None) -> bytes:
    size = len(records) if uncompressed_size is None else uncompressed_size
    body = struct.pack("<QQQI", 0, 0, size, 0) + string(b"") + struct.pack("<Q", len(records)) + records
    return record(0x06, body)


def first_chunk_offset(data: bytes) -> int:
    at = len(MAGIC)
    while True:
        opcode, length = struct.unpack_from("<BQ", data, at)
        if opcode == 0x06:
            return at
        at += 9 + length


files = {
    "empty.mcap": b"",
    "only_magic.mcap": MAGIC,
    "wrong_magic.mcap": b"\x89MCAX0\r\n" + SMALL[8:],
    "truncated.mcap": SMALL[: len(SMALL) // 2],
    # The header record declares 2^64 - 1 bytes.
    "huge_record_length.mcap": MAGIC + record(0x01, string(b"ros2"), length=2**64 - 1),
    # The header's profile string declares 4 GiB.
    "huge_string_length.mcap": MAGIC + record(0x01, struct.pack("<I", 2**32 - 1) + b"ros2"),
    # A chunk whose first record inside declares 2^62 bytes (this aborted recover).
    "huge_length_inside_chunk.mcap": MAGIC + HEADER + chunk(struct.pack("<BQ", 0x03, 2**62)),
    # A chunk that declares 2^64 - 1 bytes uncompressed.
    "huge_chunk_size.mcap": MAGIC + HEADER + chunk(b"", uncompressed_size=2**64 - 1),
    # The footer's summary start past the end of the file.
    "summary_past_end.mcap": SMALL[:-28] + struct.pack("<Q", 2**63) + SMALL[-20:],
}
# The first chunk of the committed run log declares 2^64 - 1 bytes uncompressed.
at = first_chunk_offset(SMALL) + 9 + 16
files["log_with_huge_chunk_size.mcap"] = SMALL[:at] + struct.pack("<Q", 2**64 - 1) + SMALL[at + 8 :]
# Scene files: a 10 m cell of micron beads (a neighbour grid of 10^19 cells, which aborted the
# engine's build), and TOML nested 100000 deep (a recursive parser's stack).
small_scene = (HERE / ".." / ".." / ".." / ".." / "scenes" / "small.toml").read_text()
files["huge_cell.toml"] = (
    small_scene.replace("length_m = 6.0e-3", "length_m = 10.0\nmean_radius_m = 20.0\ngap_m = 0.01\nannulus_path_m = 100.0")
    .replace("step_s = 2.0e-6", "step_s = 1.0e-9")
    .replace("width_m = 6.0e-3", "width_m = 1.0")
    + "\n[beads]\ndiameter_m = 1.0e-6\n"
).encode()
files["deep_nesting.toml"] = ("a = " + "[" * 100000 + "\n").encode()
for name, data in files.items():
    (HERE / name).write_bytes(data)
