"""Too few usable views: the error says what was rejected, or that nothing was (it used to
end in an empty "rejected:" list when the one frame was usable)."""

from __future__ import annotations

import pytest
from rig.io.sequences import detect_camera_sequence, detect_stereo_sequence

from rig.errors import TooFewPairsError
from rig.synth.render import make_stereo_sequence


@pytest.fixture(scope="module")
def one_frame(tmp_path_factory):
    out = tmp_path_factory.mktemp("one")
    gt = make_stereo_sequence(out, n_frames=1, seed=3, progress=False)
    return out, gt["board"]


def test_one_usable_camera_view(one_frame):
    out, board = one_frame
    with pytest.raises(TooFewPairsError, match=r"only 1 usable frames of 1 \(need 3\); none "
                                               "was rejected: record more views"):
        detect_camera_sequence(out / "left", board, cache=False, progress=False, workers=1)


def test_one_usable_stereo_pair(one_frame):
    out, board = one_frame
    with pytest.raises(TooFewPairsError, match=r"only 1 usable pairs of 1 .*rejections: none "
                                               r"\(record more views of the board\)"):
        detect_stereo_sequence(out / "left", out / "right", board, cache=False,
                               progress=False, workers=1)
