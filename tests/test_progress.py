"""Live progress: one log line per interval off a terminal, a rich bar on one."""

import logging

from jepa_shield.progress import RunProgress


def test_log_lines_report_units_rates_and_eta(caplog):
    caplog.set_level(logging.INFO, logger="jepa_shield.progress")
    with RunProgress("level 4", 4, "episodes", log_every_s=0.0, tty=False) as p:
        p.advance(2, success=1, collision=0)
        first = caplog.records[-1].getMessage()
        p.advance(2, success=2, collision=1)
    assert first.startswith("level 4: 2/4 episodes (50%), ") and "episodes/s" in first
    assert "success 50%, collision 0%" in first and "ETA " in first
    last = caplog.records[-1].getMessage()
    assert (
        "4/4 episodes (100%)" in last and "success 75%, collision 25%" in last and "done in" in last
    )


def test_resumed_runs_rate_only_what_this_run_did(caplog):
    caplog.set_level(logging.INFO, logger="jepa_shield.progress")
    with RunProgress("train", 10, "steps", completed=6, log_every_s=1e9, tty=False) as p:
        p.advance(1, "loss 0.5000")
        assert not caplog.records  # not yet time for a line
    assert caplog.records[-1].getMessage().startswith("train: 7/10 steps (70%)")
    assert "loss 0.5000" in caplog.records[-1].getMessage()


def test_terminal_bar_and_disabled_progress_count_alike(caplog):
    caplog.set_level(logging.INFO, logger="jepa_shield.progress")
    for kw in ({"tty": True}, {"enabled": False}):
        with RunProgress("collect", 3, **kw) as p:
            p.advance(3, success=3)
        assert p.done == 3 and p.counts["success"] == 3
    assert not caplog.records  # the bar draws itself; disabled progress says nothing
