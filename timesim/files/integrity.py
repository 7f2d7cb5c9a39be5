"""Checks that an HDF5 file is whole before it is opened: an empty, foreign or truncated
file gets a clear error naming it (an SWMR open of a truncated file can hang)."""
from __future__ import annotations

import os
from pathlib import Path

SIGNATURE = b"\x89HDF\r\n\x1a\n"
SUPERBLOCK_OFFSETS = (0, 512, 1024, 2048)   # where HDF5 looks for its superblock


def check_hdf5(path, what: str = "HDF5 file") -> None:
    """ValueError naming ``path`` if it is empty, not an HDF5 file, or shorter than the
    end-of-file address its superblock records (truncated); ``what`` names the file's
    role in the message (e.g. "run file")."""
    path = Path(path)
    size = os.path.getsize(path)
    if size == 0:
        raise ValueError(f"{path}: empty file (0 bytes), not a {what}")
    with open(path, "rb") as fh:
        head = fh.read(SUPERBLOCK_OFFSETS[-1] + 64)
    base = next((b for b in SUPERBLOCK_OFFSETS if head[b:b + 8] == SIGNATURE), None)
    if base is None:
        raise ValueError(f"{path}: not an HDF5 file (no HDF5 signature), not a {what}")
    version = head[base + 8] if len(head) > base + 8 else -1
    if version in (2, 3):          # superblock v2/v3: the end-of-file address follows
        o = head[base + 9]         # the base and extension addresses
        start = base + 12 + 2 * o
        eof = base + int.from_bytes(head[start:start + o], "little")
        if size < eof and _reports_truncation(path):
            raise ValueError(f"{path}: truncated ({size} of {eof} bytes): the {what} is "
                             "damaged or still being copied")


def _reports_truncation(path: Path) -> bool:
    """True if HDF5's own (non-SWMR) open calls the file truncated. A file that a live
    writer extends can be shorter than its superblock's address for a moment; that
    open then fails for another reason (open for writing), and the file is not refused."""
    import h5py

    try:
        h5py.File(path, "r", locking=False).close()
    except OSError as e:
        return "truncated" in str(e)
    return False
