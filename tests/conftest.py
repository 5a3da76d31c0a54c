import signal

import pytest
import torch

import corerl  # noqa: F401  (selects the GL backend before mujoco is imported)


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


_GUARDED = (signal.SIGTERM, signal.SIGINT)


@pytest.fixture(autouse=True)
def _signal_handlers_unchanged():
    """Each test leaves the worker's signal handlers as it found them: one left behind (``ray.init`` installs a
    SIGTERM handler that raises SystemExit) would fire in a later test, or between tests and end the worker."""
    before = {signum: signal.getsignal(signum) for signum in _GUARDED}
    yield
    changed = [signal.Signals(s).name for s, handler in before.items() if signal.getsignal(s) is not handler]
    for signum, handler in before.items():
        signal.signal(signum, handler if handler is not None else signal.SIG_DFL)
    assert not changed, f"the test left its own handler for {', '.join(changed)}"
