import pathlib
import sys

import torch

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
# The machine is shared and the tests are small: one thread keeps them predictable.
torch.set_num_threads(1)

REPO_ROOT = pathlib.Path(__file__).resolve().parents[2]
