"""Streaming inference keeps frame-sized buffers off the heap, so peak memory cannot grow with the
number of frames (glibc's dynamic mmap threshold otherwise sends them to the heap, which fragments).

Each check runs in a fresh interpreter: the allocator state is process-wide, and the probe needs a
known starting point. It asserts on glibc's own accounting (``mallinfo2``: bytes served by mmap),
not on resident-set numbers (``bench/infer_memory.py`` measures those).
"""

from __future__ import annotations

import json
import platform
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.skipif(
    platform.libc_ver()[0] != "glibc", reason=f"the mmap threshold is glibc's; this C library is {platform.libc_ver()[0] or 'unknown'}"
)

# After `setup` runs: a 24 MiB buffer is freed (glibc's dynamic rule then raises its threshold to
# 24 MiB); is a 20 MiB buffer then mapped on its own? Prints the bytes newly mapped for it. 20 MiB
# is more than the free space the trim threshold (16 MiB, see segtrack.utils.memory) leaves at the
# top of the heap, so the heap cannot hold it without growing.
PROBE = """
import ctypes, ctypes.util, json, sys
import numpy as np

class MallInfo2(ctypes.Structure):
    _fields_ = [(f, ctypes.c_size_t) for f in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost")]

libc = ctypes.CDLL(ctypes.util.find_library("c"))
libc.mallinfo2.restype = MallInfo2

sys.path.insert(0, sys.argv[1])
exec(sys.argv[2])
big = np.ones(24 << 20, np.uint8)
del big
before = libc.mallinfo2().hblkhd
mid = np.ones(20 << 20, np.uint8)
print(json.dumps({"mapped": int(libc.mallinfo2().hblkhd - before)}))
"""


def mapped(setup: str = "") -> int:
    proc = subprocess.run(
        [sys.executable, "-c", PROBE, str(REPO / "tests"), setup], capture_output=True, text=True, timeout=300, cwd=REPO
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return int(json.loads(proc.stdout.strip().splitlines()[-1])["mapped"])


def test_map_large_buffers_keeps_them_off_the_heap() -> None:
    # glibc's default: after the 24 MiB buffer is freed, 20 MiB comes from the heap (nothing mapped).
    assert mapped() == 0
    # Fixed threshold: mapped on its own, so freeing it returns it to the system.
    assert mapped("from segtrack.utils.memory import map_large_buffers\nassert map_large_buffers()") >= 20 << 20


def test_map_large_buffers_rejects_a_bad_threshold() -> None:
    from segtrack.utils.memory import map_large_buffers

    with pytest.raises(ValueError, match="threshold must be a positive number of bytes, got 0"):
        map_large_buffers(0)


def test_track_source_sets_the_policy_for_its_run(tmp_path: Path) -> None:
    # A few frames through the real runner (fake network) leave the fixed threshold in force.
    setup = f"""
from pathlib import Path
from segtrack.inference import OutputOptions, track_source
from segtrack.pipeline import LoadedNetwork, StreamOptions
from test_inference_runner import BrightBlobNet, FakeConfig, LOW_TRACKER, write_square_video
video = write_square_video(Path({str(tmp_path)!r}) / "clip.avi", 6)
track_source(LoadedNetwork(BrightBlobNet(), FakeConfig()), video, OutputOptions(Path({str(tmp_path)!r}) / "out"),
             StreamOptions(window=3, keep=3), LOW_TRACKER, progress=False)
"""
    assert mapped(setup) >= 20 << 20
    assert (tmp_path / "out" / "clip.txt").is_file()
