"""The process settings corerl applies to itself: glibc keeps freed memory for reuse."""

import platform
import resource

import pytest
import torch

from corerl.machine import retain_freed_memory


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc's mallopt")
def test_a_freed_large_tensor_is_reused_without_faulting_its_pages_again():
    assert retain_freed_memory() is True
    size = 40 << 20  # above the 32 MB that glibc otherwise always maps afresh
    faults = []
    for _ in range(3):
        before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        torch.empty(size, dtype=torch.uint8).fill_(1)  # touch every page, then free
        faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
    pages = size // resource.getpagesize()
    assert faults[-1] < pages // 20, faults  # by default every allocation faults all 10,240 pages again
