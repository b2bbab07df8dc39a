"""Model parameters: the two free ones of the paper (K, CCL threshold) and the rest.

The paper varies two parameters (§4.1): the Kalman gain K of the SCL's
compensation component (fixed in {0.3, 0.5, 0.7} or *dynamic*, eq. 2) and the CCL
threshold below which HL SoC triggers a strategy change ({0.3, 0.5, 0.7}). They are
the ones a per-participant fit estimates. Everything else here is a structural
choice of this implementation, documented in ``model/NOTES.md``; it has a default
and may be changed, but is not meant to be fitted.

Bad values raise :class:`common.errors.BadInput` with one line that names the
parameter and the value, which the command line turns into exit status 2
(:mod:`model.params_check` holds the checks).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from soclab.model.params_check import check_params

#: Parameters that may differ between the agents of one batch (per-agent arrays).
PER_AGENT = ("variant", "k", "threshold")
#: Every random element of the model switched off: sensorimotor noise and the CCL's
#: retrieval noise (``ModelParams.without_noise``, ``soclab paper --no-noise``).
NOISE_OFF = {
    "perception_noise": 0.0,
    "motor_delay_ticks": 0,
    "motor_jitter": 0.0,
    "retrieval_noise": 0.0,
}
#: The CCL mechanisms of the authors' code that the paper does not describe, switched
#: off (``ModelParams.without_compas_ccl``): the selection boost and the depletion
#: penalty of HL SoC and the explanation of low SoC by a hidden disturbance.
COMPAS_CCL_OFF = {"soc_boost": 0.0, "depletion_penalty": 0.0, "escalate_disturbance": False}


@dataclass(frozen=True)
class ModelParams:
    """Parameters of one agent. Build them with :meth:`full` or :meth:`baseline`.

    ``k`` is the fixed Kalman gain in [0, 1], or ``None`` for the dynamic gain of
    eq. 2. ``threshold`` is the CCL threshold in [0, 1] (``None`` for the baseline,
    which has no CCL).
    """

    variant: str = "full"  # "full" (CCL + SCL) or "baseline" (SCL only)
    k: float | None = 0.5
    threshold: float | None = 0.5

    # --- SCL: hypotheses (movement strengths), evaluation window (NOTES.md, "SCL")
    window_ticks: int = 15  # SCL evaluation window (250 ms); 1 bin = 1 px per window = 4 px/s
    n_half: int = 30  # hypotheses -n_half..+n_half bins (61, as COMPAS): +-120 px/s = steering
    move_sigma: float = 4.0  # width (bins) of the strategy's and the reaction's movement (P+, P-)
    soc_sigma: float = 2.0  # sigma (px) of a movement perceived over the window (eq. 6 kernel)
    history: int = 30  # prediction errors pooled for the precision, eq. 3 (COMPAS: 30)
    initial_soc: float = 1.0  # LL and HL SoC at the start of a run
    # --- SCL: the movement toward a goal and the inferred deviating force (drift)
    approach_s: float = 0.25  # intended velocity toward the goal = distance / approach_s, saturated
    drift_q: float = 50.0  # process variance of the drift state ((px/s)^2 per tick), Kalman filter
    goal_margin: float = 12.0  # keep the goal this far (px) from walls, beyond the half hull
    # --- CCL: what the marker colours announce (px/s; design §1 defaults)
    colour_speeds: tuple[float, float, float] = (30.0, 60.0, 120.0)  # weak, medium, strong
    # --- goal clipping: a goal stays inside the corridor up to this far ahead (s of descent)
    lookahead_s: float = 0.5
    # --- CCL
    cycle_ticks: int = 3  # one production per 50 ms (3 ticks at 60 Hz)
    monitor_window_s: float = 0.3  # action monitoring is halted this long after a selection
    strategy_offset: float = 50.0  # aO / Oa / aOO / OOa aim this far (px) beside an obstacle
    retrieval_noise: float = 0.05  # ACT-R transient activation noise s on chunk reliabilities
    field_size: int = 3  # at most this many strategies in the action field
    memory: str | None = None  # path of the declarative-memory TOML; None = model/strategies.toml
    # --- CCL: what COMPAS's productions do beyond the paper (NOTES "CCL"; design §4.3)
    soc_boost: float = 2.0  # each selection adds soc_boost x threshold to HL SoC; 0 = off
    depletion_penalty: float = 0.14  # HL SoC lost when the action field is depleted; 0 = off
    escalate_disturbance: bool = True  # low SoC unmarked -> assume a stronger hidden drift
    # --- sensorimotor noise (NOTES.md, "Sensorimotor noise"); all 0 = the noise-free model
    perception_noise: float = 1.0  # sigma (px) of Gaussian noise on the ship x the SCL perceives
    motor_delay_ticks: int = 3  # key commands reach the key 3 ticks = 50 ms later (ACT-R)
    motor_jitter: float = 0.5  # P(a key change lands 1 tick early or late), half each (ACT-R)
    # --- a person's key presses (NOTES.md, "Motor output"); deterministic: the timing
    # noise of a press is motor_jitter above. key_hold False = one-tick pulse-density keys
    key_hold: bool = True
    press_tolerance: float = 5.0  # px of movement still to make before a key goes down
    min_press_s: float = 0.1  # a press lasts at least this long (keystroke dwell, ~100 ms)
    refractory_s: float = 0.2  # no new press sooner than this after a release (s)
    # the longest submovement (s; one evaluation window): a press ends after it and the
    # movement goes on with a new press after the refractory period; None = one press per
    # movement, lasting until the movement is made (the variant of NOTES.md item 13)
    max_press_s: float | None = 0.25
    # the key-up between two submovements of one movement (s): the key is let go and
    # pressed again, one motor initiation later (ACT-R, 50 ms)
    rekey_s: float = 0.05

    def __post_init__(self) -> None:
        # a JSON round trip (the session's parameter record) turns the tuple into a list
        if isinstance(self.colour_speeds, list):
            object.__setattr__(self, "colour_speeds", tuple(self.colour_speeds))

    # ------------------------------------------------------------------ build
    @classmethod
    def full(cls, k: float = 0.5, threshold: float = 0.5, **kw: Any) -> ModelParams:
        """The full model (CCL + SCL) with a fixed K and a CCL threshold (paper §4.1)."""
        return cls(variant="full", k=k, threshold=threshold, **kw).validated()

    @classmethod
    def baseline(cls, **kw: Any) -> ModelParams:
        """The baseline: SCL only, dynamic K; it holds its own course (no goal from a CCL)."""
        return cls(variant="baseline", k=None, threshold=None, **kw).validated()

    @property
    def dynamic_k(self) -> bool:
        return self.k is None

    @property
    def uses_ccl(self) -> bool:
        return self.variant == "full"

    @property
    def noisy(self) -> bool:
        """Whether any random element (perception, motor delay/jitter, retrieval) is on."""
        return any(getattr(self, name) != off for name, off in NOISE_OFF.items())

    def without_noise(self) -> ModelParams:
        """The same agent with every random element off: a deterministic model.

        Perceptual noise, motor delay and jitter and the CCL's retrieval noise are all
        set to 0, so two seeds give the same run on a level without a seeded
        disturbance (the stochastic drift of a level is the level's, not the model's).
        """
        return self.replace(**NOISE_OFF)

    def without_compas_ccl(self) -> ModelParams:
        """The same agent without the CCL mechanisms of COMPAS that the paper does not
        describe (selection boost, depletion penalty, disturbance explanation)."""
        return self.replace(**COMPAS_CCL_OFF)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (JSON-ready) for the session's model-parameter record."""
        return asdict(self)

    def replace(self, **kw: Any) -> ModelParams:
        return replace(self, **kw).validated()

    def shared_key(self) -> tuple:
        """The structural parameters, which all agents of one batch must share."""
        return tuple(getattr(self, f.name) for f in fields(self) if f.name not in PER_AGENT)

    # --------------------------------------------------------------- validate
    def validated(self) -> ModelParams:
        """These parameters with every value checked, else a one-line BadInput.

        The checks are the declarative ones of :func:`model.params_check.check_params`,
        the same for parameters built in code and for parameters read from input.
        """
        return check_params(self)
