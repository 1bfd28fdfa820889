"""FisheyeDistill training of the fisheye-depth student: data, networks, fisheye view synthesis,
losses, export to the runner contract, and held-out evaluation (see training/README.md)."""
