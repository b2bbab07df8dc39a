"""Per-tick recording: frames, model frames, events and probe answers, validated and queued.

These calls sit on the participant's 60 Hz loop, so they only check their
arguments, turn them into rows or numpy columns (:mod:`data.columns`) and append
them to the writer's queue (:mod:`data.writer`); the database is written off this
thread. Each run keeps a running count and checksum of its frames
(:class:`~data.columns.FrameDigest`), which ``end_run`` stores, so replay can
tell a truncated or altered recording from a faithful one (docs/design.md §7).

:class:`TickRecording` is a mixin of :class:`data.recorder.Recorder`, which owns
the run states and the writer.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, NoReturn

import numpy as np
from soclab.data import columns as C
from soclab.data.schema import PROBE_SCALES, RESPONDENTS
from soclab.data.writer import Writer

_SCALE_RANGE = {"1-7": (1.0, 7.0), "0-100": (0.0, 100.0)}


@dataclass
class RunState:
    """What the recorder knows about a run it started."""

    session_id: int
    summaries_only: bool
    open: bool = True
    last_tick: int = -(2**62)
    last_model_tick: int = -(2**62)
    n_model_frames: int = 0
    digest: C.FrameDigest = field(default_factory=C.FrameDigest)

    @property
    def n_frames(self) -> int:
        return self.digest.n


class TickRecording:
    """The non-blocking ``record_*`` calls of :class:`data.recorder.Recorder`."""

    _runs: dict[int, RunState]
    _writer: Writer

    # provided by the recorder
    def _raise_writer_error(self) -> None:  # pragma: no cover - overridden
        raise NotImplementedError

    def _run(self, run_id: int) -> RunState:  # pragma: no cover - overridden
        raise NotImplementedError

    def _known_session(self, session_id: int) -> Any:  # pragma: no cover - overridden
        raise NotImplementedError

    def record_frames(
        self,
        run_id: int,
        *,
        tick: Any,
        t: Any,
        x: Any,
        y: Any,
        input: Any,  # noqa: A002 - the column's name (docs/design.md §6)
        drift: Any,
        crash: Any = False,
        suspended: Any = False,
    ) -> None:
        """Queue engine frames: scalars for one tick, or equal-length arrays for many.

        Ticks must increase strictly within a run. ``crash``/``suspended`` may be
        scalars that apply to every tick of an array batch.
        """
        st = self._runs.get(run_id)
        if st is None or not st.open or st.summaries_only or self._writer.error is not None:
            self._refuse(run_id, st, "frames")
        if isinstance(tick, (int, np.integer)):
            tick = int(tick)
            if tick <= st.last_tick:
                raise ValueError(f"run {run_id}: tick {tick} is not after tick {st.last_tick}")
            if input not in (-1, 0, 1):
                raise ValueError(f"run {run_id}: input must be -1, 0 or 1, not {input!r}")
            data = (
                tick,
                C.finite("t", t),
                C.finite("x", x),
                C.finite("y", y),
                int(input),
                C.finite("drift", drift),
                bool(crash),
                bool(suspended),
            )
            st.last_tick = tick
            st.digest.add_row(data)
            self._writer.put(("f", (run_id, *data)))
            return
        ticks = C.tick_array(run_id, tick, st.last_tick)
        n = ticks.size
        if n == 0:
            return
        given = {"t": t, "x": x, "y": y, "input": input, "drift": drift}
        given |= {"crash": crash, "suspended": suspended}
        cols = [ticks]
        for name in C.FRAME_DATA_COLUMNS[1:]:
            dtype = C.FRAME_DTYPES[name]
            if dtype == "<f8":
                cols.append(C.float_column(run_id, name, given[name], n, allow_nan=False))
            elif dtype == "u1":
                cols.append(C.column(run_id, name, given[name], n, np.bool_))
            else:
                col = C.column(run_id, name, given[name], n, np.int8)
                if not np.isin(col, (-1, 0, 1)).all():
                    raise ValueError(f"run {run_id}: {name} must be -1, 0 or 1")
                cols.append(col)
        st.last_tick = int(ticks[-1])
        st.digest.add_columns(cols)
        self._writer.put(("F", (run_id, cols)))

    def record_model_frames(
        self,
        run_id: int,
        *,
        tick: Any,
        ll_soc: Any = None,
        hl_soc: Any = None,
        k: Any = None,
        f: Any = None,
        pi: Any = None,
        drift_estimate: Any = None,
        goal_x: Any = None,
        strategy: Any = None,
        field_size: Any = None,
    ) -> None:
        """Queue a model's per-tick internals (docs/design.md §4.5): scalars or arrays; NaN → NULL."""
        st = self._runs.get(run_id)
        if st is None or not st.open or st.summaries_only or self._writer.error is not None:
            self._refuse(run_id, st, "model frames")
        given = {"ll_soc": ll_soc, "hl_soc": hl_soc, "k": k, "f": f, "pi": pi}
        given |= {"drift_estimate": drift_estimate, "goal_x": goal_x}
        given |= {"strategy": strategy, "field_size": field_size}
        if isinstance(tick, (int, np.integer)):
            tick = int(tick)
            if tick <= st.last_model_tick:
                raise ValueError(
                    f"run {run_id}: model tick {tick} is not after tick {st.last_model_tick}"
                )
            row = (run_id, tick, *(_model_value(n, given[n]) for n in C.MODEL_DATA_COLUMNS[1:]))
            st.last_model_tick = tick
            st.n_model_frames += 1
            self._writer.put(("m", row))
            return
        ticks = C.tick_array(run_id, tick, st.last_model_tick)
        n = ticks.size
        if n == 0:
            return
        cols = [ticks]
        for name in C.MODEL_DATA_COLUMNS[1:]:
            cols.append(_model_column(run_id, name, given[name], n))
        st.last_model_tick = int(ticks[-1])
        st.n_model_frames += n
        self._writer.put(("M", (run_id, cols)))

    def record_event(
        self,
        run_id: int | None,
        tick: int | None,
        kind: str,
        payload: Mapping[str, Any] | None = None,
        t_ns: int | None = None,
        session_id: int | None = None,
    ) -> None:
        """Queue an event; ``run_id=None`` with ``session_id`` for a session-level event."""
        if self._writer.error is not None:
            self._raise_writer_error()
        if run_id is not None:
            sid = self._run(run_id).session_id
        elif session_id is not None:
            self._known_session(session_id)
            sid = session_id
        else:
            raise ValueError("record_event needs a run_id or a session_id")
        self._writer.put(
            (
                "e",
                {
                    "session_id": sid,
                    "run_id": run_id,
                    "tick": None if tick is None else int(tick),
                    "kind": C.text(kind, "event kind", 32),
                    "t_ns": None if t_ns is None else int(t_ns),
                    "payload": dict(payload) if payload is not None else None,
                },
            )
        )

    def record_probe(
        self,
        run_id: int,
        *,
        tick: int,
        probe: str,
        question: str,
        scale: str,
        rating: float,
        rt_ms: float | None = None,
        respondent: str = "human",
        ll_soc: float | None = None,
        hl_soc: float | None = None,
        marker_path: Sequence[Any] | None = None,
        t_ns: int | None = None,
    ) -> None:
        """Queue a probe answer (participant or model) on the ``1-7`` or ``0-100`` scale."""
        if self._writer.error is not None:
            self._raise_writer_error()
        self._run(run_id)
        if scale not in PROBE_SCALES:
            raise ValueError(f"probe scale must be one of {PROBE_SCALES}, not {scale!r}")
        if respondent not in RESPONDENTS:
            raise ValueError(f"respondent must be one of {RESPONDENTS}, not {respondent!r}")
        lo, hi = _SCALE_RANGE[scale]
        value = float(rating)
        if not lo <= value <= hi:
            raise ValueError(f"rating {value} is outside the {scale} scale")
        self._writer.put(
            (
                "p",
                {
                    "run_id": run_id,
                    "tick": int(tick),
                    "probe": C.text(probe, "probe name", 64),
                    "question": str(question),
                    "scale": scale,
                    "rating": value,
                    "rt_ms": C.opt_float(rt_ms),
                    "respondent": respondent,
                    "ll_soc": C.opt_float(ll_soc),
                    "hl_soc": C.opt_float(hl_soc),
                    "marker_path": list(marker_path) if marker_path is not None else None,
                    "t_ns": None if t_ns is None else int(t_ns),
                },
            )
        )

    def _refuse(self, run_id: int, st: RunState | None, what: str) -> NoReturn:
        self._raise_writer_error()
        if st is None:
            raise ValueError(f"run {run_id} was not started by this recorder")
        if st.summaries_only:
            raise ValueError(f"run {run_id} belongs to a summaries-only session: no {what}")
        raise ValueError(f"run {run_id} has ended; cannot record {what}")


def _model_value(name: str, value: Any) -> Any:
    """One model-frame value for its column (floats: NaN → None)."""
    dtype = C.MODEL_DTYPES[name]
    if value is None:
        return None
    if dtype == "<f8":
        return C.opt_float(value)
    if dtype == "O":
        return C.text(value, name, C.STRATEGY_MAX_LEN)
    return int(value)


def _model_column(run_id: int, name: str, value: Any, n: int) -> np.ndarray:
    """``n`` model-frame values of one column (absent floats NaN, absent others None)."""
    dtype = C.MODEL_DTYPES[name]
    if dtype == "<f8":
        return C.float_column(run_id, name, np.nan if value is None else value, n)
    if dtype == "O":
        return C.strategy_column(value, n)
    if value is None:
        return np.full(n, None, dtype=object)
    return C.column(run_id, name, value, n, np.int64)
