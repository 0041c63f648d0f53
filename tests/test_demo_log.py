"""The run log survives being killed: a subprocess writing events is SIGKILLed mid-run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest

from labarm.errors import InputError
from labarm.tasks.log import LogWarning, RunLog, events_array, read_log, to_jsonable


def test_roundtrip_and_types(tmp_path):
    p = tmp_path / "log.jsonl"
    with RunLog(p, keep=("control",)) as log:
        log({"kind": "meta", "q": np.arange(3.0), "n": np.int64(4), "bad": float("nan"), "ok": np.bool_(True)})
        for k in range(5):
            log({"kind": "control", "t": k * 0.01, "q": np.full(2, k, float)})
    ev = read_log(p)
    assert ev[0] == {"kind": "meta", "q": [0.0, 1.0, 2.0], "n": 4, "bad": None, "ok": True}
    ctl = read_log(p, kinds=("control",))
    np.testing.assert_allclose(events_array(ctl, "q")[:, 0], np.arange(5.0))
    assert len(log.events["control"]) == 5
    with pytest.raises(InputError, match="closed"):
        log({"kind": "x"})
    with pytest.raises(InputError, match="no such file"):
        read_log(tmp_path / "missing.jsonl")
    assert to_jsonable({"a": (np.float32(1.5), [np.inf])}) == {"a": [1.5, [None]]}


def test_truncated_last_line_is_ignored(tmp_path):
    p = tmp_path / "log.jsonl"
    p.write_text('{"kind":"a","t":0}\n{"kind":"a","t":1}\n{"kind":"a","t"')
    assert [e["t"] for e in read_log(p)] == [0, 1]


def test_killed_writer_leaves_a_readable_log(tmp_path):
    p = tmp_path / "log.jsonl"
    code = (
        "import sys, numpy as np\n"
        "from labarm.tasks.log import RunLog\n"
        f"log = RunLog({str(p)!r})\n"
        "k = 0\n"
        "while True:\n"
        "    log({'kind': 'control', 'k': k, 'q': np.full(7, k, float)})\n"
        "    if k == 200: print('ready', flush=True)\n"
        "    k += 1\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, env={**os.environ})
    try:
        assert proc.stdout.readline().strip() == b"ready"
        time.sleep(0.05)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    ev = read_log(p)
    ks = [e["k"] for e in ev]
    assert len(ks) > 200 and ks == list(range(len(ks)))  # complete, in order, no gap
    assert ev[-1]["q"] == [float(ks[-1])] * 7
    json.loads(p.read_text().splitlines()[0])


def test_append_extends_a_closed_log_and_every_line_is_whole(tmp_path):
    p = tmp_path / "log.jsonl"
    with RunLog(p) as log:
        for k in range(3):
            log({"kind": "control", "k": k})
        log({"kind": "result", "status": "interrupted"})
    assert log.closed
    with RunLog(p, append=True) as log2:  # what `labarm demo` does after SIGTERM/SIGINT
        log2({"kind": "signal", "signal": "SIGTERM"})
    ev = read_log(p)
    assert [e["kind"] for e in ev] == ["control"] * 3 + ["result", "signal"]
    assert [json.loads(x)["kind"] for x in p.read_text().splitlines()] == [e["kind"] for e in ev]
    with RunLog(p) as log3:  # without append the log is replaced
        log3({"kind": "meta"})
    assert read_log(p) == [{"kind": "meta"}]


def test_a_handler_raising_between_events_leaves_only_whole_lines(tmp_path):
    # SIGTERM handled as in `labarm demo`: the handler raises, the writer records a result
    p = tmp_path / "log.jsonl"
    code = (
        "import signal, numpy as np\n"
        "from labarm.tasks.log import RunLog\n"
        "def stop(s, f): raise KeyboardInterrupt\n"
        "signal.signal(signal.SIGTERM, stop)\n"
        f"log = RunLog({str(p)!r})\n"
        "k = 0\n"
        "try:\n"
        "    while True:\n"
        "        log({'kind': 'control', 'k': k, 'q': np.full(7, k, float)})\n"
        "        if k == 200: print('ready', flush=True)\n"
        "        k += 1\n"
        "except KeyboardInterrupt:\n"
        "    log({'kind': 'result', 'status': 'interrupted', 'k': k})\n"
        "log.close()\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, env={**os.environ})
    try:
        assert proc.stdout.readline().strip() == b"ready"
        time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        proc.wait(20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0
    lines = p.read_text().splitlines()
    ev = [json.loads(x) for x in lines]  # no half line anywhere
    assert ev[-1]["kind"] == "result" and [e["k"] for e in ev[:-1]] == list(range(len(ev) - 1))
    assert ev[-1]["k"] in (len(ev) - 1, len(ev) - 2)  # the event being written when the signal came is whole or absent


def test_a_corrupt_line_in_the_middle_hides_nothing_after_it(tmp_path):
    p = tmp_path / "log.jsonl"
    p.write_text('{"kind": "a"}\n{bad\n{"kind": "b"}\n{"kind": "c", "t": 1}\n{"kind": "d"')  # last line cut by a kill
    with pytest.warns(LogWarning, match=r"line 2 is not JSON"):
        ev = read_log(p)
    assert [e["kind"] for e in ev] == ["a", "b", "c"]
    with pytest.raises(InputError, match=r"log\.jsonl: line 2 is not JSON"):
        read_log(p, strict=True)
    p.write_text('{"kind": "a"}\n{"kind": "d"')  # only the truncated tail: no warning
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert read_log(p, strict=True) == [{"kind": "a"}]
