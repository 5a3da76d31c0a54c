import pytest
import torch

import corerl  # noqa: F401  (selects the GL backend before mujoco is imported)


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)
