"""Fuzz: the registration JSON of ``rig guide --frame camera --registration`` (owned by
"poses").  The arm is not driven: ``guide_to_target`` is replaced by a stand-in that records
the goal, so that an accepted file can be checked against the file itself."""

import json

import numpy as np
import pytest

import guidance
from rig.cli import main
from rig.errors import CliError
from tests.fuzz.fuzzing import BUDGETS, check_parser, json_contents

X_CAM = [0.1, -0.05, 0.8]
DOC = {"T_base_cam": [[0.0, -0.5, 0.8660254037844386, 0.2], [-1.0, 0.0, 0.0, 0.1],
                      [0.0, -0.8660254037844386, -0.5, 1.2], [0.0, 0.0, 0.0, 1.0]],
       "marker_offset": [0.0, 0.0, 0.01], "rms_m": 1e-4}


class Moved(BaseException):  # noqa: N818 - not an error: the arm would have been commanded
    """``guide_to_target`` was reached with this goal.

    A ``BaseException``: ``rig``'s ``main`` turns every ``Exception`` it does not know into
    a printed traceback and exit 1, and this one must reach the test.
    """


def _stand_in(target, **kwargs):
    raise Moved(np.asarray(target, float))


@pytest.mark.parametrize("profile", BUDGETS)
def test_registration_json(profile, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(guidance, "guide_to_target", _stand_in)
    monkeypatch.setattr(guidance, "Puma560", lambda tool=None: None)
    path = tmp_path / "registration.json"

    def parse(content: bytes):
        path.write_bytes(content)
        try:
            rc = main(["guide", "--frame", "camera", "--registration", str(path),
                       "--target", *map(str, X_CAM)])
        except Moved as m:
            return content, m.args[0]
        finally:
            capsys.readouterr()
        assert rc == 2
        raise CliError("refused")  # main printed one line and exited 2

    def valid(result):
        content, goal = result
        T = np.asarray(json.loads(content)["T_base_cam"], float)
        R = T[:3, :3]
        assert np.all(np.isfinite(T)) and T.shape == (4, 4)
        # rigid within the documented tolerance (1e-6 of scale or shear), with a margin
        np.testing.assert_allclose(R.T @ R, np.eye(3), rtol=0, atol=2e-6)
        assert np.linalg.det(R) > 0
        np.testing.assert_allclose(goal, R @ X_CAM + T[:3, 3], atol=1e-12)

    check_parser(profile, json_contents(DOC), parse, valid)
