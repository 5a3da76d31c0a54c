"""The process settings corerl applies to itself: glibc keeps freed memory for reuse."""

import json
import platform
import subprocess
import sys

import pytest

_FAULTS = """
import json, resource, sys, torch
from corerl.machine import retain_freed_memory
retained = retain_freed_memory() if sys.argv[1] == "retain" else None
size = 40 << 20  # above the 32 MB that glibc otherwise always maps afresh
faults = []
for _ in range(16):
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    torch.empty(size, dtype=torch.uint8).fill_(1)  # touch every page, then free
    faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
print(json.dumps({"retained": retained, "faults": faults, "pages": size // resource.getpagesize()}))
"""


def _faults(mode: str) -> dict:
    """Minor page faults of 16 successive 40 MB allocations in a fresh process (no other test's threads or heap)."""
    done = subprocess.run([sys.executable, "-c", _FAULTS, mode], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc's mallopt")
def test_a_freed_large_tensor_is_reused_without_faulting_its_pages_again():
    retained, default = _faults("retain"), _faults("default")
    pages = retained["pages"]
    assert retained["retained"] is True
    # torch asks for 64-byte-aligned blocks, which do not fit exactly in the block the last one freed, so the first
    # few still take fresh pages until two freed neighbours merge (after 2 to 11 allocations when measured); from
    # then on the merged block is handed out again
    assert max(retained["faults"][-4:]) < pages // 20, retained
    assert min(default["faults"][-4:]) > pages * 9 // 10, default  # glibc's default maps and faults all pages anew
