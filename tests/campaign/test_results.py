"""results.jsonl on its own: whole rows or none — a torn last line is skipped on reading and cut
before the next append, a short write is taken back out, numpy values serialise, timings are
what ``without_timings`` drops at any depth."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from labarm.campaign.results import RESULTS_NAME, ResultsFile, _json_default, read_rows, without_timings


def test_rows_round_trip_compact_and_synced(tmp_path, monkeypatch):
    p = tmp_path / RESULTS_NAME
    assert RESULTS_NAME == "results.jsonl"
    synced = []
    real_fsync = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (synced.append(fd), real_fsync(fd))[1])
    with ResultsFile(p) as f:
        f.append({"seed": 0, "ok": True, "x": np.float64(0.5), "n": np.int64(3), "q": np.arange(3.0), "b": np.bool_(True)})
        f.append({"seed": 1, "ok": False})
    assert len(synced) == 2  # every row synced before the next
    text = p.read_text()
    assert text == '{"seed":0,"ok":true,"x":0.5,"n":3,"q":[0.0,1.0,2.0],"b":true}\n{"seed":1,"ok":false}\n'
    assert read_rows(p) == [{"seed": 0, "ok": True, "x": 0.5, "n": 3, "q": [0.0, 1.0, 2.0], "b": True}, {"seed": 1, "ok": False}]
    assert oct(p.stat().st_mode & 0o777) == oct(0o644 & ~_umask())
    with ResultsFile(p) as f:  # appends, never truncates whole rows
        f.append({"seed": 2})
    assert [r["seed"] for r in read_rows(p)] == [0, 1, 2]
    f.close()  # closing twice is harmless
    assert f._fd is None


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


def test_a_torn_last_line_is_skipped_then_cut(tmp_path):
    p = tmp_path / RESULTS_NAME
    p.write_bytes(b'{"seed": 0}\n{"seed": 1}\n{"seed": 2, "ha')
    assert [r["seed"] for r in read_rows(p)] == [0, 1]
    with ResultsFile(p) as f:
        assert p.read_bytes() == b'{"seed": 0}\n{"seed": 1}\n'  # cut at once, before any append
        f.append({"seed": 2})
    assert [r["seed"] for r in read_rows(p)] == [0, 1, 2]
    # a file of one torn line: cut to empty
    q = tmp_path / "one.jsonl"
    q.write_bytes(b'{"seed": 7')
    ResultsFile(q).close()
    assert q.read_bytes() == b""
    q.write_bytes(b"{")  # one byte of a row
    ResultsFile(q).close()
    assert q.read_bytes() == b""
    # an intact file is left alone; an empty one too
    r = tmp_path / "ok.jsonl"
    r.write_bytes(b'{"seed": 3}\n')
    ResultsFile(r).close()
    assert r.read_bytes() == b'{"seed": 3}\n'
    ResultsFile(tmp_path / "new.jsonl").close()
    assert (tmp_path / "new.jsonl").read_bytes() == b""


def test_read_rows_keeps_only_whole_rows_with_an_integer_seed(tmp_path):
    p = tmp_path / RESULTS_NAME
    assert read_rows(p) == [] and read_rows(tmp_path) == []  # missing; a directory
    p.write_text('\n{"seed": 1}\n   \n[1, 2]\n{"seed": "2"}\n{"seed": 2.0}\nnot json\n{"no": 1}\n{"seed": 3, "x": [1]}\n')
    assert read_rows(p) == [{"seed": 1}, {"seed": 3, "x": [1]}]
    assert read_rows(str(p)) == read_rows(p)


def test_a_short_write_is_taken_back_out(tmp_path, monkeypatch):
    p = tmp_path / RESULTS_NAME
    with ResultsFile(p) as f:
        f.append({"seed": 0})
        real_write = os.write

        def short(fd, data):
            return real_write(fd, data[:5])  # a full disk: only 5 bytes land

        monkeypatch.setattr(os, "write", short)
        with pytest.raises(OSError, match=r"results\.jsonl: short write \(5 of 11 bytes\)$"):
            f.append({"seed": 1})
        monkeypatch.setattr(os, "write", real_write)
        assert p.read_bytes() == b'{"seed":0}\n'  # the partial row is gone
        f.append({"seed": 2})
    assert [r["seed"] for r in read_rows(p)] == [0, 2]


def test_json_default_and_without_timings():
    assert _json_default(np.float32(0.25)) == 0.25 and type(_json_default(np.int32(3))) is int
    assert _json_default(np.array([[1, 2]])) == [[1, 2]]
    with pytest.raises(TypeError, match="^not JSON-serialisable: set$"):
        _json_default({1})
    with pytest.raises(TypeError):
        json.dumps({"x": object()}, default=_json_default)
    row = {"seed": 1, "wall_s": 2.0, "cpu_s": 1.0, "plan_wall_s": 0.3, "walls": 4, "steps": [{"wall_s": 1, "ok": True, "move_wall_s": 2}],
           "nested": {"cpu_s": 3, "d": [{"x_wall_s": 1, "y": 2}]}}
    assert without_timings(row) == {"seed": 1, "walls": 4, "steps": [{"ok": True}], "nested": {"d": [{"y": 2}]}}
    assert without_timings([1, {"wall_s": 1}]) == [1, {}] and without_timings(5) == 5
