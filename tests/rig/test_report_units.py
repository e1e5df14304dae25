"""Numbers a person reads (issue 22 item 2): a goal typed in millimetres is named as such,
counts agree with their noun, the arrival error is in the tool-tip unit (mm)."""

from __future__ import annotations

from rig.cli import main
from rig.demo.report import _count


def test_a_target_in_millimetres_is_named(capsys):
    assert main(["guide", "--target", "500", "100", "400"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "out of reach" in err[0]
    assert "--target is in metres (0.5 0.1 0.4), not millimetres" in err[0]


def test_a_target_in_metres_out_of_reach_gets_no_millimetre_hint(capsys):
    assert main(["guide", "--target", "3", "0", "0.5"]) == 2
    err = capsys.readouterr().err
    assert "out of reach" in err and "millimetres" not in err


def test_counts_agree_with_their_noun():
    assert [_count(n, "correction") for n in (0, 1, 3)] == [
        "0 corrections", "1 correction", "3 corrections"]


def test_guide_prints_lengths_in_m_and_mm(capsys):
    assert main(["guide", "--target", "0.5", "0.1", "0.4"]) == 0
    out = capsys.readouterr().out
    assert "µm" not in out and " mm, joints" in out
