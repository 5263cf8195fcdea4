import pytest

from tests.support.synth import make_recording


@pytest.fixture(scope="session")
def synth_train(tmp_path_factory):
    return make_recording(tmp_path_factory.mktemp("synth") / "train.h5", seconds=90.0, seed=0)


@pytest.fixture(scope="session")
def synth_empty(tmp_path_factory):
    """The synthetic room with nobody in it, and no position or velocity to read."""
    return make_recording(tmp_path_factory.mktemp("synth") / "empty.h5", seconds=10.0, seed=2, empty=True,
                          position=False, velocity=False)


@pytest.fixture(scope="session")
def synth_test(tmp_path_factory):
    return make_recording(tmp_path_factory.mktemp("synth") / "test.h5", seconds=30.0, seed=1)
