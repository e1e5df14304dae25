"""Too few usable views: the error says what was rejected, or that nothing was (it used to
end in an empty "rejected:" list when the one frame was usable)."""

from __future__ import annotations

import pytest

from rig.detection.camera_pass import detect_camera_sequence
from rig.detection.stereo_pass import detect_stereo_sequence
from rig.errors import TooFewPairsError
from rig.io.frames import open_camera, open_stereo
from rig.synth.render import make_stereo_sequence
from rig.targets.boards import parse_board


@pytest.fixture(scope="module")
def one_frame(tmp_path_factory):
    out = tmp_path_factory.mktemp("one")
    gt = make_stereo_sequence(out, n_frames=1, seed=3, progress=False)
    return out, gt["board"]


def test_one_usable_camera_view(one_frame):
    out, board = one_frame
    with pytest.raises(TooFewPairsError, match=r"only 1 usable frames of 1 \(need 3\); none "
                                               "was rejected: record more views"):
        detect_camera_sequence(open_camera(out / "left", "left"), parse_board(board),
                               cache=False, progress=False, workers=1)


def test_one_usable_stereo_pair(one_frame):
    out, board = one_frame
    with pytest.raises(TooFewPairsError, match=r"only 1 usable pairs of 1 .*rejections: none "
                                               r"\(record more views of the board\)"):
        detect_stereo_sequence(open_stereo(out / "left", out / "right"), parse_board(board),
                               cache=False, progress=False, workers=1)
