"""The daemon and sway: a job that ends swaying is filed done with sway_exceeded (journal,
result file, ``cfstream status``), and a job that would start into sway no motion can calm
stays queued behind a hold that names the amplitude; a job of steps runs as one job."""

from __future__ import annotations

import json
import re

import yaml
from daemon_support import REPO, SHORT_JOB, wait_until

from cfstream.streamer.cli.status import format_status


def _config_with_modes(modes):
    """config.yaml with design modes that are not its plant's: its moves end swaying."""
    tree = yaml.safe_load((REPO / "config.yaml").read_text())
    tree["axes"]["trolley"]["modes"] = modes
    return yaml.safe_dump(tree)


def test_a_job_ending_swaying_is_flagged_and_the_next_waits_on_a_hold(daemons):
    daemon = daemons(config_text=_config_with_modes([1.2, 2.2])).start()
    swaying = daemon.submit(SHORT_JOB.format(distance=1.0), "a.yaml")["job"]
    end = daemon.wait_terminal(swaying)
    assert end["event"] == "done" and end["sway_exceeded"] is True
    assert end["residual_vibration"] > 0.005
    result = json.loads(next((daemon.state_dir / "done").glob("*.result.json")).read_text())
    assert result["status"] == "done" and result["sway_exceeded"] is True
    assert result["axes"]["trolley"]["sway_exceeded"] is True
    waiting = daemon.submit(SHORT_JOB.format(distance=0.5), "b.yaml")["job"]
    status = wait_until(lambda: (s := daemon.request("status"))["state"] == "held" and s, 20,
                        "the queue held")
    assert re.match(rf"trolley sways {end['residual_vibration'] * 100:.3f} cm \(measured\), "
                    r"above its residual_tolerance 0\.500 cm", status["held"]), status["held"]
    assert f"(job {waiting} b" in status["held"]
    assert daemon.events_of(waiting) == ["accepted"]  # never started, still queued
    assert [q["job"] for q in status["queue"]] == [waiting]
    table = format_status(status)
    assert f"{swaying} a done swaying ({end['residual_vibration'] * 100:.3f} cm)" in table


def test_a_job_of_steps_is_one_job_and_ends_home(daemons):
    daemon = daemons().start()
    job = daemon.submit("steps: [{axis: trolley, distance: 1.0}, {dwell: 0.5},"
                        " {axis: trolley, target: 0.0}]\n", "tb.yaml")["job"]
    end = daemon.wait_terminal(job)
    assert end["event"] == "done" and "sway_exceeded" not in end
    assert abs(end["positions"]["trolley"]) < 2e-4  # m: as a single 1 m move ends (0.084 mm)
    result = json.loads(next((daemon.state_dir / "done").glob("*.result.json")).read_text())
    assert [s["status"] for s in result["steps"]] == ["done"] * 3
    assert daemon.events_of(job).count("started") == 1
