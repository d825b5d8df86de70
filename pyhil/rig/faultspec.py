"""Faults a scenario injects (`[[fault]]` tables) and what must happen (`[fault.expect]`).

    [[fault]]
    kind = "silence"          # one of KINDS
    target = "TMC"            # a message ("TMC_Status") or a node ("TMC", "ISG", "ECU", "BMS", "DRV", "CHS")
    start_s = 20.0
    duration_s = 2.0          # optional: without it the fault stays to the end
    [fault.expect]
    detect_flags = ["TM_LOST", "SAFE_STOP"]
    detect_within_ms = 40
    reaction = "safe_stop"
    recovers = true
    recovery_needs_release = true

docs/faults.md ("Fault injection from scenarios") describes every kind and field. The
flag names and bits are those of /work/spec-safety.md (fault_flags, 32 bits).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from cantools.database.can import Database, Message

from pyhil.can.dbc import CHECKSUM, COUNTER
from pyhil.errors import UserError

FLAG_BITS: dict[str, int] = {
    "PEDAL_LOST": 0, "SPEED_LOST": 1, "TM_LOST": 2, "TM_LIM_LOST": 3, "ISG_LOST": 4, "ISG_LIM_LOST": 5,
    "ENG_LOST": 6, "BMS_LOST": 7, "BMS_LIM_LOST": 8, "PEDAL_BOTH": 9, "SOC_JUMP": 10,
    "SPEED_IMPLAUSIBLE": 11, "SIGNAL_RANGE": 12, "TORQUE_MON": 13, "ENG_SPEED_IMPLAUSIBLE": 14,
    "SAFE_STOP": 15, "ACC_RANGE": 16, "DRIVER_RELEASE": 17, "SAFETY_CLAMP": 18,
}

Number = (int, float)
# kind -> {parameter: (types, required, default)}
FRAME_KINDS: dict[str, dict[str, tuple[Any, bool, Any]]] = {
    "loss": {"count": (int, False, None), "every_n": (int, False, 1)},
    "delay": {"delay_ms": (Number, True, None), "jitter_ms": (Number, False, 0.0), "seed": (int, False, 1)},
    "duplicate": {"every_n": (int, False, 1)},
    "reorder": {},
    "counter_freeze": {},
    "counter_jump": {"step": (int, False, 5)},
    "crc": {"xor": (int, False, 0xFF)},
    "dlc": {"dlc": (int, False, None)},
    "value": {"signal": (str, True, None), "value": (Number, False, None), "offset": (Number, False, None),
              "raw": (int, False, None)},
    "silence": {},
}
CONTROLLER_KINDS = {"controller_restart": {}, "controller_stop": {}}
RIG_KINDS = {"rig_restart": {}}
KINDS: dict[str, dict[str, tuple[Any, bool, Any]]] = {**FRAME_KINDS, **CONTROLLER_KINDS, **RIG_KINDS}
COMMON = {"kind", "target", "start_s", "duration_s", "expect"}
REACTIONS = ("safe_stop", "electric_only", "no_drive", "none")
EXPECT: dict[str, tuple[Any, Any]] = {
    "detect_flags": ((list, str), None),
    "detect_within_ms": (Number, None),
    "reaction": (str, None),
    "recovers": (bool, False),
    "recover_within_ms": (Number, 500.0),
    "drive_resumes_within_s": (Number, None),
    "recovery_needs_release": (bool, False),
    "tolerated": (bool, False),
    "plant_torque_zero_within_ms": (Number, None),
}


class FaultSpecError(UserError):
    """A [[fault]] table is unusable; the message names the field (the loader adds the file)."""


@dataclass(frozen=True)
class Expect:
    """What the run must show for one fault (docs/faults.md)."""

    detect_flags: tuple[str, ...] = ()
    detect_within_ms: float | None = None
    reaction: str | None = None
    recovers: bool = False
    recover_within_ms: float = 500.0
    drive_resumes_within_s: float | None = None
    recovery_needs_release: bool = False
    tolerated: bool = False
    plant_torque_zero_within_ms: float | None = None

    @property
    def detect_mask(self) -> int:
        mask = 0
        for name in self.detect_flags:
            mask |= 1 << FLAG_BITS[name]
        return mask

    @property
    def empty(self) -> bool:
        return self == Expect()


@dataclass(frozen=True)
class FaultSpec:
    index: int
    kind: str
    target: str
    start_s: float
    duration_s: float | None  # None: to the end of the run
    frame_ids: tuple[int, ...] = ()  # the frames a frame-level fault acts on
    params: dict[str, Any] = field(default_factory=dict)
    expect: Expect = field(default_factory=Expect)

    @property
    def end_s(self) -> float | None:
        return None if self.duration_s is None else self.start_s + self.duration_s

    @property
    def label(self) -> str:
        span = "permanent" if self.duration_s is None else f"{self.duration_s:g} s"
        return f"{self.kind} {self.target} at {self.start_s:g} s ({span})"


def node_messages(db: Database) -> dict[str, tuple[Message, ...]]:
    """The rig's nodes and the messages each sends (from the DBC's senders)."""
    out: dict[str, list[Message]] = {}
    for m in db.messages:
        for sender in m.senders:
            if sender not in ("VCU", "RIG"):
                out.setdefault(sender, []).append(m)
    return {k: tuple(v) for k, v in out.items()}


def _typed(where: str, v: Any, types: Any) -> Any:
    if isinstance(v, bool) and types is not bool:
        raise FaultSpecError(f"field '{where}' has the wrong type (bool)")
    if not isinstance(v, types):
        raise FaultSpecError(f"field '{where}' has the wrong type ({type(v).__name__})")
    return v


def _signal_range(sig) -> tuple[int, int]:
    if sig.is_signed:
        return -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
    return 0, (1 << sig.length) - 1


def _check_value(where: str, msg: Message, p: dict[str, Any]) -> None:
    names = [s.name for s in msg.signals if s.name not in (COUNTER, CHECKSUM)]
    if p["signal"] not in names:
        raise FaultSpecError(f"field '{where}.signal' = {p['signal']!r}: not a signal of {msg.name} "
                             f"(one of {', '.join(names)})")
    given = [k for k in ("value", "offset", "raw") if p.get(k) is not None]
    if len(given) != 1:
        raise FaultSpecError(f"'{where}': give exactly one of 'value', 'offset' and 'raw' for kind 'value'")
    sig = msg.get_signal_by_name(p["signal"])
    lo, hi = _signal_range(sig)
    if "raw" in given:
        raw = p["raw"]
    elif "value" in given:
        raw = round((p["value"] - sig.offset) / sig.scale)
    else:
        return
    if not lo <= raw <= hi:
        raise FaultSpecError(f"field '{where}.{given[0]}': raw {raw} does not fit signal {sig.name} "
                             f"({sig.length} bits, raw {lo}..{hi})")


def _expect(where: str, doc: Any, kind: str) -> Expect:
    if doc is None:
        return Expect()
    if not isinstance(doc, dict):
        raise FaultSpecError(f"'{where}' must be a table ([fault.expect])")
    values: dict[str, Any] = {}
    for key, v in doc.items():
        if key not in EXPECT:
            raise FaultSpecError(f"unknown field '{where}.{key}' (known: {', '.join(EXPECT)})")
        values[key] = _typed(f"{where}.{key}", v, EXPECT[key][0])
    flags = values.get("detect_flags", ())
    flags = (flags,) if isinstance(flags, str) else tuple(flags)
    for name in flags:
        if not isinstance(name, str) or name not in FLAG_BITS:
            raise FaultSpecError(f"field '{where}.detect_flags': {name!r} is not a fault flag "
                                 f"(one of {', '.join(FLAG_BITS)})")
    if flags and "detect_within_ms" not in values:
        raise FaultSpecError(f"'{where}': detect_flags needs detect_within_ms")
    if "detect_within_ms" in values and not flags:
        raise FaultSpecError(f"'{where}': detect_within_ms needs detect_flags")
    if values.get("tolerated") and flags:
        raise FaultSpecError(f"'{where}': a tolerated fault sets no flags: drop detect_flags or tolerated")
    if values.get("reaction") is not None and values["reaction"] not in REACTIONS:
        raise FaultSpecError(f"field '{where}.reaction' = {values['reaction']!r}: one of {', '.join(REACTIONS)}")
    for key in ("detect_within_ms", "recover_within_ms", "drive_resumes_within_s", "plant_torque_zero_within_ms"):
        if key in values and not 0 < values[key] <= 3.6e6:
            raise FaultSpecError(f"field '{where}.{key}' = {values[key]:g} must be positive")
    if kind == "controller_stop" and values.get("recovers"):
        raise FaultSpecError(f"'{where}': a stopped controller does not come back (recovers = false)")
    values["detect_flags"] = flags
    return Expect(**values)


def parse_fault(i: int, doc: Any, db: Database, run_s: float) -> FaultSpec:
    """One [[fault]] table, checked against the DBC and the run's length."""
    where = f"fault[{i}]"
    if not isinstance(doc, dict):
        raise FaultSpecError(f"'{where}' must be a table ([[fault]])")
    kind = doc.get("kind")
    if kind is None:
        raise FaultSpecError(f"missing field '{where}.kind' (one of {', '.join(KINDS)})")
    if not isinstance(kind, str) or kind not in KINDS:
        raise FaultSpecError(f"field '{where}.kind' = {kind!r}: one of {', '.join(KINDS)}")
    spec = KINDS[kind]
    for key in doc:
        if key not in COMMON and key not in spec:
            known = sorted(COMMON | set(spec))
            raise FaultSpecError(f"unknown field '{where}.{key}' for kind {kind!r} (known: {', '.join(known)})")
    if "start_s" not in doc:
        raise FaultSpecError(f"missing field '{where}.start_s'")
    start = float(_typed(f"{where}.start_s", doc["start_s"], Number))
    if not 0.0 <= start < run_s:
        raise FaultSpecError(f"field '{where}.start_s' = {start:g} outside the run [0, {run_s:g})")
    dur = doc.get("duration_s")
    if dur is not None:
        dur = float(_typed(f"{where}.duration_s", dur, Number))
        if dur < 0.0 or (dur == 0.0 and kind != "controller_restart"):
            raise FaultSpecError(f"field '{where}.duration_s' = {dur:g} must be positive (omit it: permanent)")
    if kind == "controller_stop" and dur is not None:
        raise FaultSpecError(f"'{where}': controller_stop is permanent (use controller_restart with duration_s)")
    if kind == "rig_restart" and not dur:
        raise FaultSpecError(f"missing field '{where}.duration_s': how long the rig's nodes are down")
    if kind == "controller_restart" and dur is None:
        dur = 0.0  # restarted at once (vcu_init between two tasks)
    params: dict[str, Any] = {}
    for key, (types, required, default) in spec.items():
        if key in doc:
            params[key] = _typed(f"{where}.{key}", doc[key], types)
        elif required:
            raise FaultSpecError(f"missing field '{where}.{key}' for kind {kind!r}")
        else:
            params[key] = default
    target, ids = _target(where, kind, doc.get("target"), db)
    _check_params(where, kind, params, ids, db)
    return FaultSpec(i, kind, target, start, dur, ids, params, _expect(f"{where}.expect", doc.get("expect"), kind))


def _target(where: str, kind: str, target: Any, db: Database) -> tuple[str, tuple[int, ...]]:
    if kind in CONTROLLER_KINDS or kind in RIG_KINDS:
        want = "VCU" if kind in CONTROLLER_KINDS else "RIG"
        if target not in (None, want):
            raise FaultSpecError(f"field '{where}.target' = {target!r}: kind {kind!r} acts on {want!r}")
        return want, ()
    nodes = node_messages(db)
    messages = {m.name: m for ms in nodes.values() for m in ms}
    if target is None:
        raise FaultSpecError(f"missing field '{where}.target' (a message: {', '.join(messages)}; "
                             f"or a node: {', '.join(nodes)})")
    if not isinstance(target, str):
        raise FaultSpecError(f"field '{where}.target' has the wrong type ({type(target).__name__})")
    if target in messages:
        return target, (messages[target].frame_id,)
    if target in nodes and kind != "value":
        return target, tuple(m.frame_id for m in nodes[target])
    what = "a message" if kind == "value" else "a message or a node"
    choices = ", ".join(messages) if kind == "value" else ", ".join([*messages, *nodes])
    raise FaultSpecError(f"field '{where}.target' = {target!r}: {what} the rig sends ({choices})")


def _check_params(where: str, kind: str, p: dict[str, Any], ids: tuple[int, ...], db: Database) -> None:
    def positive(key: str, lo: float, hi: float) -> None:
        v = p.get(key)
        if v is not None and not lo <= v <= hi:
            raise FaultSpecError(f"field '{where}.{key}' = {v:g} outside [{lo:g}, {hi:g}]")

    positive("count", 1, 10**9)
    positive("every_n", 1, 10**6)
    positive("delay_ms", 0, 10_000)
    positive("jitter_ms", 0, 10_000)
    positive("xor", 1, 255)
    positive("dlc", 0, 8)
    if kind == "counter_jump":
        positive("step", 2, 15)
    if kind == "delay" and p["jitter_ms"] > p["delay_ms"]:
        raise FaultSpecError(f"'{where}': jitter_ms ({p['jitter_ms']:g}) larger than delay_ms "
                             f"({p['delay_ms']:g}): frames cannot arrive before they are sent")
    if kind == "dlc" and p["dlc"] is not None:
        for fid in ids:
            if p["dlc"] == db.get_message_by_frame_id(fid).length:
                raise FaultSpecError(f"field '{where}.dlc' = {p['dlc']}: that is the DBC length")
    if kind == "value":
        _check_value(where, db.get_message_by_frame_id(ids[0]), p)


def parse_faults(docs: Any, db: Database, run_s: float) -> tuple[FaultSpec, ...]:
    """Every [[fault]] of a scenario (the loader adds the file to FaultSpecError's
    message and raises it as ScenarioError)."""
    if not isinstance(docs, list):
        raise FaultSpecError("'fault' must be an array of tables ([[fault]])")
    return tuple(parse_fault(i, d, db, run_s) for i, d in enumerate(docs))
