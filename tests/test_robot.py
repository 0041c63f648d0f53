"""labarm.robot's URDF loader on malformed files: joint graphs that are not trees (loops,
self-loops, two parents, missing links, several roots), non-numeric attributes, non-UTF-8
files. Graph cases run in a child process under an alarm, so a loader that hangs (as it did
on loops) fails the test instead of hanging the suite."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from labarm.errors import ModelError
from labarm.robot import load_urdf

LOAD_TIMEOUT_S = 5  # alarm inside the child, after its imports
CHILD_TIMEOUT_S = 120  # outer guard, imports included on a loaded machine

_CHILD = textwrap.dedent(
    """
    import json, signal, sys
    from labarm.robot import load_urdf
    text, kwargs, alarm_s = json.loads(sys.stdin.read())
    signal.alarm(alarm_s)  # default action: the process dies, the parent sees a signal
    try:
        m = load_urdf(text, **kwargs)
    except Exception as exc:
        print(json.dumps({"type": type(exc).__name__, "message": str(exc)}))
    else:
        print(json.dumps({"type": None, "dof": m.dof, "joints": list(m.joint_names)}))
    """
)


def _load_bounded(text: str, **kwargs) -> dict:
    """load_urdf(text, **kwargs) in a child process that may run LOAD_TIMEOUT_S seconds."""
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD],
        input=json.dumps([text, kwargs, LOAD_TIMEOUT_S]),
        capture_output=True,
        text=True,
        timeout=CHILD_TIMEOUT_S,
    )
    assert proc.returncode == 0, f"load_urdf did not return within {LOAD_TIMEOUT_S} s (rc {proc.returncode}): {proc.stderr[-2000:]}"
    return json.loads(proc.stdout)


def _urdf(links, joints) -> str:
    """A URDF with the given link names and (name, parent, child) revolute joints."""
    ls = "".join(f"<link name='{l}'/>" for l in links)
    js = "".join(
        f"<joint name='{n}' type='revolute'><parent link='{p}'/><child link='{c}'/>"
        "<axis xyz='0 0 1'/><origin xyz='0 0 0.1'/><limit lower='-1' upper='1' velocity='1' effort='10'/></joint>"
        for n, p, c in joints
    )
    return f"<robot name='t'>{ls}{js}</robot>"


LOOP_WITH_ROOT = _urdf("rabc", [("jra", "r", "a"), ("jab", "a", "b"), ("jbc", "b", "c"), ("jca", "c", "a")])
LOOP_MSG = "URDF: kinematic loop a → b → c → a (joints 'jab', 'jbc', 'jca'); closed chains are not supported: a URDF must be a tree"


def test_bounded_loader_loads_a_good_chain():
    # the positive control: the child process really loads and reports
    res = _load_bounded(_urdf("rab", [("j1", "r", "a"), ("j2", "a", "b")]), tip_link="b")
    assert res == {"type": None, "dof": 2, "joints": ["j1", "j2"]}


@pytest.mark.parametrize("kwargs", [{}, {"tip_link": "c"}, {"tip_link": "b", "base_link": "r"}])
def test_kinematic_loop_is_named(kwargs):
    # used to spin forever (no tip) or grow memory at ~60 MB/s (tip_link given)
    assert _load_bounded(LOOP_WITH_ROOT, **kwargs) == {"type": "ModelError", "message": LOOP_MSG}


def test_loop_without_root_and_a_detached_loop():
    res = _load_bounded(_urdf("abc", [("jab", "a", "b"), ("jbc", "b", "c"), ("jca", "c", "a")]), tip_link="a")
    assert res == {"type": "ModelError", "message": LOOP_MSG}
    # a valid chain base → l1 with a separate loop x ⇄ y: one root, but the file is not a tree
    text = _urdf(["base", "l1", "x", "y"], [("j1", "base", "l1"), ("jxy", "x", "y"), ("jyx", "y", "x")])
    for kwargs in ({}, {"tip_link": "y"}):
        res = _load_bounded(text, **kwargs)
        assert res["type"] == "ModelError"
        assert res["message"].startswith("URDF: kinematic loop x → y → x (joints 'jxy', 'jyx')")


@pytest.mark.parametrize("kwargs", [{}, {"tip_link": "a"}])
def test_self_loop_is_named(kwargs):
    res = _load_bounded(_urdf("ra", [("j1", "r", "a"), ("jaa", "a", "a")]), **kwargs)
    assert res == {
        "type": "ModelError",
        "message": "URDF: joint 'jaa' has link 'a' as both parent and child (a self-loop); a joint connects two different links",
    }


def test_link_with_two_parents():
    # a diamond r → a → c, r → b → c: no directed cycle, but c has two parent joints
    text = _urdf("rabc", [("jra", "r", "a"), ("jrb", "r", "b"), ("jac", "a", "c"), ("jbc", "b", "c")])
    res = _load_bounded(text, tip_link="c")
    assert res == {
        "type": "ModelError",
        "message": "URDF: link 'c' has 2 parent joints: 'jac' (from link 'a'), 'jbc' (from link 'b'); each link may have"
        " one parent joint (a URDF is a tree; closed kinematic loops are not supported)",
    }


def test_joint_naming_a_missing_link():
    res = _load_bounded(_urdf("ra", [("j1", "r", "a"), ("j2", "a", "ghost")]))
    assert res == {"type": "ModelError", "message": "URDF: joint 'j2' refers to missing link 'ghost' as its child; links: 'r', 'a'"}
    res = _load_bounded(_urdf("ra", [("j0", "nowhere", "r"), ("j1", "r", "a")]))
    assert res["message"] == "URDF: joint 'j0' refers to missing link 'nowhere' as its parent; links: 'r', 'a'"


def test_several_roots():
    text = _urdf(["r", "a", "s", "b"], [("j1", "r", "a"), ("j2", "s", "b")])
    res = _load_bounded(text)
    assert res == {
        "type": "ModelError",
        "message": "URDF: expected one root link (a link that is no joint's child), found 2: ['r', 's']; "
        "connect them with joints or pass base_link",
    }
    # naming the base picks one tree
    assert _load_bounded(text, base_link="s") == {"type": None, "dof": 1, "joints": ["j2"]}


def test_duplicate_and_nameless_elements():
    with pytest.raises(ModelError, match="^URDF: link 'a' is defined twice; link names must be unique$"):
        load_urdf(_urdf("raa", [("j1", "r", "a")]))
    with pytest.raises(ModelError, match="^URDF: joint 'j1' is defined twice; joint names must be unique$"):
        load_urdf(_urdf("rab", [("j1", "r", "a"), ("j1", "a", "b")]))


_GOOD_JOINT = (
    "<joint name='elbow' type='{type}'><parent link='r'/><child link='a'/>"
    "<origin xyz='{xyz}' rpy='{rpy}'/><axis xyz='{axis}'/>"
    "<limit lower='{lower}' upper='{upper}' velocity='{velocity}' effort='{effort}'/></joint>"
)
_GOOD = {"type": "revolute", "xyz": "0 0 0.1", "rpy": "0 0 0", "axis": "0 0 1", "lower": "-1", "upper": "1", "velocity": "2", "effort": "10"}


def _one_joint(**change) -> str:
    return "<robot name='t'><link name='r'/><link name='a'/>" + _GOOD_JOINT.format(**{**_GOOD, **change}) + "</robot>"


def test_one_joint_urdf_loads():
    m = load_urdf(_one_joint())
    assert m.joint_names == ("elbow",)
    np.testing.assert_allclose([m.q_lower[0], m.q_upper[0], m.qd_max[0]], [-1.0, 1.0, 2.0])
    np.testing.assert_allclose(m.screw_axes[0], [0, 0, 0, 0, 0, 1], atol=1e-15)


@pytest.mark.parametrize(
    "change, message",
    [
        ({"lower": "abc"}, "URDF: joint 'elbow' <limit lower='abc'> is not a number; expected one finite number"),
        ({"upper": "1,5"}, "URDF: joint 'elbow' <limit upper='1,5'> is not a number; expected one finite number"),
        ({"upper": "nan"}, "URDF: joint 'elbow' <limit upper='nan'> is not a number; expected one finite number"),
        ({"velocity": "fast"}, "URDF: joint 'elbow' <limit velocity='fast'> is not a number; expected one finite number"),
        ({"effort": "lots"}, "URDF: joint 'elbow' <limit effort='lots'> is not a number; expected one finite number"),
        ({"type": "continuous", "velocity": "x"}, "URDF: joint 'elbow' <limit velocity='x'> is not a number"),
        ({"type": "prismatic", "lower": ""}, "URDF: joint 'elbow' <limit lower=''> is not a number"),
        ({"xyz": "0 0 abc"}, "URDF: joint 'elbow' origin xyz = '0 0 abc' is not 3 numbers"),
        ({"rpy": "0 zero 0"}, "URDF: joint 'elbow' origin rpy = '0 zero 0' is not 3 numbers"),
        ({"axis": "0 0 up"}, "URDF: joint 'elbow' axis = '0 0 up' is not 3 numbers"),
        ({"lower": "1", "upper": "-1"}, "URDF: joint 'elbow' <limit lower=1 upper=-1>: lower must be < upper"),
    ],
)
def test_non_numeric_attributes_name_joint_attribute_and_value(change, message):
    with pytest.raises(ModelError) as exc:
        load_urdf(_one_joint(**change))
    assert str(exc.value).startswith(message)


def test_non_utf8_file_and_folder(tmp_path):
    p = tmp_path / "latin1.urdf"
    p.write_bytes(_one_joint().replace("name='t'", "name='caf\xe9'").encode("latin-1"))
    with pytest.raises(ModelError) as exc:
        load_urdf(p)
    assert str(exc.value) == f"URDF: {p} is not UTF-8 text (byte 0xe9 at offset 16)"
    with pytest.raises(ModelError, match="is a folder, not a file"):
        load_urdf(tmp_path)
    # the same text in UTF-8 loads, with the file's robot name
    p.write_text(_one_joint().replace("name='t'", "name='caf\xe9'"), encoding="utf-8")
    assert load_urdf(p).name == "caf\xe9"
