"""The stage boundaries (go2_safety.experiment.stages) against the classes that implement them: every
protocol method exists on its implementations and accepts every call the protocol allows (checked on
the signatures with ``inspect``, the way python-control's kwargs_test checks the package itself)."""

from __future__ import annotations

import inspect

import pytest

from bridge.guard_client import GuardClient
from bridge.link import Go2Link
from go2_safety.experiment import stages
from go2_safety.experiment.nodes import PerceptionNode
from go2_safety.experiment.pipeline import PerceptionStage, PlannerStage, PlanningStage, SafetyStage
from perception.pipeline import PerceptionPipeline
from poisson_h import SafetyField
from go2_safety.safety_function import SafetyFunction

P = inspect.Parameter

IMPLEMENTATIONS = [
    (stages.PerceptionStep, PerceptionStage), (stages.PerceptionStep, PerceptionPipeline),
    (stages.PerceptionStep, PerceptionNode),
    (stages.FieldStep, SafetyStage),
    (stages.PlannerStep, PlannerStage),
    (stages.PlanningStep, PlanningStage),
    (stages.CommandSink, Go2Link), (stages.CommandSink, GuardClient),
]


def _problems(proto_fn, impl_fn) -> list[str]:
    """Calls the protocol's signature allows that the implementation's would refuse."""
    want = [p for p in inspect.signature(proto_fn).parameters.values() if p.name != "self"]
    have = [p for p in inspect.signature(impl_fn).parameters.values() if p.name != "self"]
    by_name = {p.name: p for p in have}
    positional = [p for p in have if p.kind in (P.POSITIONAL_ONLY, P.POSITIONAL_OR_KEYWORD)]
    var_pos = any(p.kind == P.VAR_POSITIONAL for p in have)
    var_kw = any(p.kind == P.VAR_KEYWORD for p in have)
    out, used = [], set()
    for i, w in enumerate(want):
        if w.kind in (P.POSITIONAL_ONLY, P.POSITIONAL_OR_KEYWORD):
            if i < len(positional):
                used.add(positional[i].name)
                if w.kind == P.POSITIONAL_OR_KEYWORD and positional[i].name != w.name:
                    out.append(f"argument {i} is {positional[i].name!r}, the protocol calls it {w.name!r}")
            elif not var_pos:
                out.append(f"takes no positional argument {i} ({w.name!r})")
        if w.kind in (P.POSITIONAL_OR_KEYWORD, P.KEYWORD_ONLY):
            h = by_name.get(w.name)
            if h is None and not var_kw:
                out.append(f"has no parameter {w.name!r}")
            elif h is not None:
                used.add(h.name)
                if h.kind == P.POSITIONAL_ONLY:
                    out.append(f"{w.name!r} cannot be passed by name")
                if w.default is not P.empty and h.default is P.empty:
                    out.append(f"{w.name!r} is optional in the protocol but required here")
    for h in have:
        if h.name not in used and h.default is P.empty and h.kind not in (P.VAR_POSITIONAL, P.VAR_KEYWORD):
            out.append(f"requires {h.name!r}, which the protocol never passes")
    return out


def _methods(proto) -> list[str]:
    return [n for n, v in vars(proto).items() if callable(v) and not n.startswith("_")]


@pytest.mark.parametrize("proto, impl", IMPLEMENTATIONS, ids=lambda x: x.__name__)
def test_implementation_accepts_every_call_of_its_protocol(proto, impl):
    assert _methods(proto), proto
    assert issubclass(impl, proto), f"{impl.__name__} lacks a method of {proto.__name__}"
    for name in _methods(proto):
        bad = _problems(getattr(proto, name), getattr(impl, name))
        assert not bad, f"{impl.__name__}.{name}: " + "; ".join(bad)


def test_the_checker_refuses_what_it_should():
    """The signature check itself, on hand-written signatures (its references)."""
    def proto(self, stamp: float, image, robot_pose, received: float | None = None): ...

    def renamed(self, t, image, robot_pose, received=None): ...
    def required_extra(self, stamp, image, robot_pose, received=None, *, scale): ...
    def no_default(self, stamp, image, robot_pose, received): ...
    def fine(self, stamp, image, robot_pose, received=None, extra=1): ...

    assert _problems(proto, renamed) == ["argument 0 is 't', the protocol calls it 'stamp'", "has no parameter 'stamp'"]
    assert _problems(proto, required_extra) == ["requires 'scale', which the protocol never passes"]
    assert _problems(proto, no_default) == ["'received' is optional in the protocol but required here"]
    assert _problems(proto, fine) == []


def test_the_field_the_builder_returns_is_a_safety_function():
    """FieldStep returns a SafetyFunction: the poisson_h field has its three methods."""
    assert issubclass(SafetyField, SafetyFunction)
