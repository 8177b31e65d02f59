import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)


@pytest.fixture(scope="session")
def synth_dir(tmp_path_factory):
    from .synth import generate

    d = tmp_path_factory.mktemp("synth")
    generate(str(d), n_views=12)
    return str(d)
