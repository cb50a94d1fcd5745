"""``loadsim stream-send``: the frames it sends are what a stream load reads (an expression in t,
a CSV column replayed, duplicates on request), it stops by itself after its duration with a
one-line summary, and bad options get one line, never a traceback."""

import json
import math
import threading
import time

import numpy as np
import pytest

from loadsim.cli.main import main
from loadsim.errors import ConfigError
from loadsim.profiles import Profile
from loadsim.runtime.external_load import open_external
from loadsim.runtime.stream_sender import expression
from tests.virtual_loads import free_udp_port, stream_profile


def _received(argv: list[str], port: int, capsys) -> tuple[float, dict, dict]:
    """Run ``loadsim stream-send`` with ``argv`` in a thread while a stream load on ``port``
    reads each millisecond; the last value read, the load's statistics and the sender's JSON."""
    stream = open_external(Profile.model_validate(stream_profile(port, stale_after_s=5.0)).virtual_load, 0.001)
    codes = []
    sender = threading.Thread(target=lambda: codes.append(main(["stream-send", "--port", str(port), *argv, "--json"])))
    try:
        sender.start()
        while sender.is_alive():
            value = stream.evaluate(0.0, 0.0, 0.0, 0.0)
            time.sleep(0.001)
        sender.join()
        time.sleep(0.01)
        value = stream.evaluate(0.0, 0.0, 0.0, 0.0)
        info = stream.info()
    finally:
        stream.close()
    assert codes == [0]
    return value, info, json.loads(capsys.readouterr().out)


def test_an_expression_is_sent_at_the_rate_and_stops_by_itself(capsys):
    port = free_udp_port()
    value, info, summary = _received(["--force-n", "100*t + 5*sin(2*pi*t)", "--rate-hz", "500", "--duration-s", "0.4"], port, capsys)
    assert summary["frames"] == 200 and not summary["interrupted"] and summary["port"] == port
    assert 0.39 < summary["elapsed_s"] < 2.0
    assert info["frames"] + info["lost"] == 200 and info["frames"] > 150 and info["dropped"] == info["malformed"] == 0
    assert value == pytest.approx(100 * 0.4 + 5 * math.sin(2 * math.pi * 0.4), abs=1e-4)  # the last frame's, as float32


def test_a_csv_column_is_replayed_for_the_files_length_and_duplicates_are_dropped(tmp_path, capsys):
    path = tmp_path / "manoeuvre.csv"
    time_s = np.arange(0, 0.301, 0.01)
    np.savetxt(path, np.column_stack([time_s, 3 + 20 * time_s, -time_s]), delimiter=",", header="time_s,q_kpa,other", comments="")
    value, info, summary = _received(["--replay", str(path), "--column", "q_kpa", "--duplicate-every", "10"], free_udp_port(), capsys)
    assert summary["frames"] == 300
    assert value == pytest.approx(3 + 20 * 0.3, abs=1e-5)
    assert info["dropped"] == 2 * 30  # each 10th frame again and the one before it


def test_expressions():
    assert expression("400*sin(2*pi*2*t)")(0.125) == pytest.approx(400)
    assert expression("max(0, t - 1) ** 2 % 7")(4.0) == pytest.approx(2)
    for text, reason in (
        ("__import__('os')", "is not allowed"),
        ("t.real", "is not allowed"),
        ("[t]", "is not allowed"),
        ("sin(t, k=1)", "is not allowed"),
        ("sin(", "is not an expression"),
        ("log(t)", "fails at t = 0 s: math domain error"),
        ("9 ** 9 ** 9", "fails at t = 0 s"),
        ("1 / t", "fails at t = 0 s"),
    ):
        with pytest.raises(ConfigError, match="^--force-n: ") as caught:
            expression(text, "--force-n")
        assert reason in str(caught.value), text


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--port", "70000", "--force-n", "t", "--duration-s", "1"], "--port 70000: a UDP port is 1 to 65535"),
        (["--port", "47000", "--force-n", "t", "--duration-s", "1", "--rate-hz", "0"], "--rate-hz 0: above 0 and at most 10000"),
        (["--port", "47000", "--force-n", "t"], "--duration-s: needed with an expression"),
        (["--port", "47000", "--force-n", "t", "--duration-s", "-1"], "--duration-s -1: above 0"),
        (["--port", "47000", "--force-n", "x", "--duration-s", "1"], "--force-n: 'x' is not allowed"),
        (["--port", "47000", "--force-n", "t", "--column", "q", "--duration-s", "1"], "--column goes with --replay"),
        (["--port", "47000", "--replay", "/nonexistent.csv"], "--replay /nonexistent.csv: No such file or directory"),
        (["--port", "47000", "--force-n", "t", "--condition", "t"], "not allowed with argument --force-n"),
        (["--port", "47000"], "one of the arguments --force-n --condition --replay is required"),
        (["--port", "47000", "--force-n", "1e30 * exp(100 * t)", "--duration-s", "1"], "failed after"),
    ],
)
def test_bad_options_get_one_line(argv, message, capsys):
    try:
        code = main(["stream-send", *argv])
    except SystemExit as exit:  # argparse's own errors
        code = exit.code
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
