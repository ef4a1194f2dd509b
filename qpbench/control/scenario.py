"""The paper's world, built once per track: model, waypoints, LQR gain, LQR lap.

Or the world of a drone that flies (``model = "ltv"``, on the nonlinear plant): MPC and
LMPC predict with the plant's equations linearised along their plan at every step
(:mod:`qpbench.control.ltv`), their QPs carry the bounds the vehicle holds (its plant
file's tilt, tilt rate and thrust range), and the LQR lap that starts LMPC is flown with
its inputs clipped into them (:class:`~qpbench.control.lqr.SaturatedLQR`).

Also the QP formulations of MPC and LMPC with the paper's settings (NOTES) in both
constraint forms (docs/constraints.md), so every case of an experiment is built
the same way: ``paper``, the authors' QP to the letter, and ``safe``, exact penalties, a
tube 0.5 m inside the true one and LMPC's cost in steps of lap time.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from formulations.horizon import AffineModel, Boxes, Horizon, TrackSlack
from formulations.lmpc import LMPCFormulation
from formulations.mpc import MPCFormulation
from formulations.terminal import TerminalSlack
from qpbench.control.lqr import AffineGain, LQRController, SaturatedLQR, affine_lqr
from qpbench.control.ltv import AlongThePlan, check_model, stage_pattern
from qpbench.control.mpc import MPC_LEAD_M, MPCParameters
from qpbench.control.receding import StepParameters
from qpbench.control.safe_set import (
    GAMMA_SS,
    SAFE_SET_FROM,
    LMPCParameters,
    MultiLapParameters,
    SafeSet,
    pick_laps,
)
from qpbench.errors import ConfigError
from qpbench.untrusted import shown
from qpbench.world.drone import (
    DT,
    INPUT_BOUND,
    N_INPUTS,
    N_STATES,
    POSITION,
    STATE_BOUND,
    DroneModel,
)
from qpbench.world.plant import NonlinearPlant
from qpbench.world.sim import LapLimits, LapResult, Plant, fly_lap
from qpbench.world.track import Track
from qpbench.world.waypoints import Waypoints

HORIZON = 30
SAFE_SET_POINTS = 60
Q_ETA = 1e4
"""Quadratic track-slack weight of the paper form, per step (cost 1/2 Q_eta eta^2)."""
Q_MU_LMPC = 1e6
Q_MU_MPC = 1.0
COST_UNIT = GAMMA_SS * DT
"""The safe form's LMPC cost unit: one step of lap time (500 in the paper's units)."""
RHO_MPC = 2e5
"""The safe form's exact track penalty of MPC, per metre of MPC's cost: on every QP of
PIQP's MPC lap the optimum kept to the rows wherever they could hold (docs/constraints.md)."""
RHO_LMPC = 1e3
"""The safe form's exact track penalty of LMPC, steps of lap time per metre: the largest
that any QP of PIQP's five LMPC laps needed to be exact (docs/constraints.md)."""
W_MU_LMPC = 20.0
"""The safe form's cap on LMPC's marginal terminal cost, steps per unit of state: the 99th
percentile of the hard terminal rows' multipliers (docs/constraints.md)."""
Q_MU_STEPS = Q_MU_LMPC / COST_UNIT
"""The paper's terminal weight in steps: below its cap the safe form's Huber term is the
paper's quadratic one."""
SAFE_MARGIN_M = 0.5
"""How far inside the true tube the safe form's hyperplanes sit (m). With the exact
penalty the QP leaves its hyperplanes only where they cannot hold; with a 0.05 m margin
that happened at the turn near s = 350 m by up to 0.37 m. At 0.5 m the tangent
hyperplane of an outer tube wall (radius 17.5 m) admits nothing more than 0.1 m outside
the true tube within 4.5 m of its waypoint, which covers where the applied state x_1
lands relative to its safe-set point."""
CONSTRAINTS = ("paper", "safe")


@dataclass(frozen=True)
class ConstraintForm:
    """How the track rows and the terminal rows are softened, and where the tube sits.

    ``mpc_slack`` and ``lmpc_slack`` soften the track rows of MPC and LMPC;
    ``lmpc_terminal`` LMPC's terminal rows, whose cost-to-go is written in units of
    ``cost_unit``, relative to each window's smallest when ``relative_cost``.
    """

    name: str
    mpc_slack: TrackSlack
    lmpc_slack: TrackSlack
    lmpc_terminal: TerminalSlack
    cost_unit: float
    relative_cost: bool
    margin: float

    @classmethod
    def named(cls, name: str) -> ConstraintForm:
        """``paper``: the authors' QP; ``safe``: exact penalties, lap-time units, a margin."""
        ones = np.ones(N_STATES)
        if name == "paper":
            return cls(name, TrackSlack("quadratic", Q_ETA), TrackSlack("quadratic", Q_ETA),
                       TerminalSlack("quadratic", Q_MU_LMPC * ones), 1.0, False, 0.0)
        if name == "safe":
            return cls(name, TrackSlack("exact", RHO_MPC), TrackSlack("exact", RHO_LMPC),
                       TerminalSlack("huber", Q_MU_STEPS * ones, W_MU_LMPC * ones), COST_UNIT,
                       False, SAFE_MARGIN_M)
        raise ConfigError(f"unknown constraints {shown(name)} "
                          f"(choose from {', '.join(CONSTRAINTS)})")

    def check_track(self, track: Track) -> None:
        """The form's tube, ``margin`` inside the track's, must be left on both axes.

        Raises
        ------
        ConfigError
            For a track no more than twice the margin wide or high: its every MPC and LMPC
            QP would ask the drone into an empty tube (a 0.8 m wide track in the safe form
            failed 262 of 323 solves and stalled).

        """
        narrowest = min(track.width, track.height)
        if self.margin > 0 and narrowest <= 2 * self.margin:
            raise ConfigError(
                f"the {self.name} constraints keep the drone {self.margin:g} m inside the "
                f"tube, and track {shown(track.name)} is {narrowest:g} m "
                f"{'wide' if track.width <= track.height else 'high'}: it leaves no tube "
                f"(a track over {2 * self.margin:g} m wide and high, or --constraints paper)")


def check_lead(lead: float, track: Track, what: str) -> None:
    """MPC's target ``lead`` must lie within one lap of ``track`` (``what`` names the lead)."""
    if lead > track.length:
        raise ConfigError(f"{what} {lead:g} m is longer than track {shown(track.name)} "
                          f"({track.length:.4g} m): the target would lap it")


def check_tracks(tracks: Iterable[Track], constraints: Iterable[str]) -> None:
    """Each track leaves a tube in each constraint form (:meth:`ConstraintForm.check_track`)."""
    forms = [ConstraintForm.named(name) for name in constraints]
    for track in tracks:
        for form in forms:
            form.check_track(track)


def input_range(model: str, plant: Plant | None
                ) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
    """The input bounds MPC and LMPC hold in ``model``, as plain numbers.

    The vehicle's (its plant file's) in ``ltv``; None for the paper's symmetric ones.
    """
    if model != "ltv" or not isinstance(plant, NonlinearPlant):
        return None
    bounds = plant.params.bounds
    return tuple(bounds.u_lo.tolist()), tuple(bounds.u_hi.tolist())


class World:
    """Everything the cases of one track share."""

    def __init__(
        self, track: Track, horizon: int = HORIZON, safe_set_points: int = SAFE_SET_POINTS,
        plant: Plant | None = None, mpc_lead: float = MPC_LEAD_M, model: str = "affine",
        lap_limits: LapLimits | None = None,
    ) -> None:
        """The world of ``track``; its laps are flown on ``plant``, the model when None.

        ``lap_limits`` end the LQR lap that every case shares as they end the cases' own
        laps (the run's ``RunOptions.limits``); the defaults when None.

        MPC's target sits ``mpc_lead`` metres ahead of the drone along the centreline.
        MPC and LMPC predict with ``model``: ``affine``, the paper's, or ``ltv``, the
        nonlinear ``plant`` linearised along the plan, within its bounds (module docstring).
        """
        check_model(model, plant)
        if horizon < 1:
            raise ConfigError(f"horizon N must be at least 1, got {horizon}")
        if safe_set_points < 1:
            raise ConfigError(f"K_SS must be at least 1, got {safe_set_points}")
        if not (math.isfinite(mpc_lead) and mpc_lead > 0):
            raise ConfigError(f"MPC's lead must be a positive number of metres, got {mpc_lead}")
        self.mpc_lead = mpc_lead
        self.lap_limits = LapLimits() if lap_limits is None else lap_limits
        self.track = track
        self.model = DroneModel.paper()
        self.waypoints = Waypoints(track)
        self.N, self.K = horizon, safe_set_points
        self.affine = AffineModel(self.model.A, self.model.B, self.model.C, POSITION)
        self.boxes = Boxes(-STATE_BOUND, STATE_BOUND, -INPUT_BOUND, INPUT_BOUND)
        self.plant = plant
        """What the laps are flown on when it is not the controllers' model (None)."""
        self.model_name = model
        """What MPC and LMPC predict with: ``affine`` or ``ltv``."""
        self.vehicle: NonlinearPlant | None = None
        """The plant MPC and LMPC linearise, and whose bounds they hold (``ltv`` only)."""
        if model == "ltv" and isinstance(plant, NonlinearPlant):
            self.vehicle = plant
            bounds = plant.params.bounds
            self.boxes = Boxes(bounds.x_lo, bounds.x_hi, bounds.u_lo, bounds.u_hi)

    @cached_property
    def gain(self) -> AffineGain:
        """The LQR gain with Q = I10, R = I3."""
        return affine_lqr(self.model, np.eye(N_STATES), np.eye(N_INPUTS))

    def lqr_controller(self) -> LQRController | SaturatedLQR:
        """The paper's LQR chasing its hopping target; saturated to the vehicle's bounds."""
        lqr = LQRController(self.model, self.waypoints, self.gain)
        if self.vehicle is None:
            return lqr
        return SaturatedLQR(lqr, self.boxes.u_lo, self.boxes.u_hi,
                            self.vehicle.params.max_tilt)

    @cached_property
    def lqr_lap(self) -> LapResult:
        """The LQR lap, flown on past the finish for a full safe set."""
        return fly_lap(self.model, self.waypoints, self.lqr_controller(),
                       extra_steps=self.K + self.N, limits=self.lap_limits, plant=self.plant)

    def horizon(self, slack: TrackSlack) -> Horizon:
        """The shared horizon with these track rows; its stages vary in the ``ltv`` model."""
        varying = None if self.vehicle is None else stage_pattern(self.vehicle)
        return Horizon(self.affine, self.N, self.boxes, slack, varying)

    def along_the_plan(self, params: StepParameters) -> StepParameters:
        """``params`` as the model flies them: linearised along the plan in ``ltv``."""
        if self.vehicle is None:
            return params
        return AlongThePlan(params, self.vehicle, self.model.hover_input)

    def mpc(self, form: ConstraintForm) -> MPCFormulation:
        """Eq. (1) with Q = I, R = I around hover, P from the Riccati solution, Q_mu = I."""
        return MPCFormulation(
            self.horizon(form.mpc_slack), np.eye(N_STATES), np.eye(N_INPUTS),
            self.model.hover_input, self.gain.P, Q_MU_MPC * np.eye(N_STATES),
        )

    def lmpc(self, form: ConstraintForm, laps: int = 1) -> LMPCFormulation:
        """Eq. (2) with Q = R = 0 and the form's terminal slack and cost unit.

        Its safe set has ``laps`` laps of ``K_SS`` points each (1, the paper's).
        """
        if laps < 1:
            raise ConfigError(f"the safe set takes at least 1 lap, got {laps}")
        return LMPCFormulation(self.horizon(form.lmpc_slack), self.K * laps, form.lmpc_terminal,
                               form.cost_unit, form.relative_cost,
                               step_cost=GAMMA_SS * DT / form.cost_unit)

    def mpc_parameters(self, formulation: MPCFormulation,
                       form: ConstraintForm) -> StepParameters:
        """MPC's per-step values: its target ahead on the centreline and the form's tube."""
        return self.along_the_plan(
            MPCParameters(formulation, self.waypoints, self.mpc_lead, form.margin))

    def lmpc_parameters(
        self, formulation: LMPCFormulation, lap: LapResult, form: ConstraintForm
    ) -> StepParameters:
        """LMPC's per-step values for the lap after ``lap``, whose trajectory is the safe set.

        The lap's states and inputs, its extension past the finish line included, with the
        form's tube around them (the paper's recipe: one lap, ``K_SS`` points a step).
        """
        return self.along_the_plan(LMPCParameters(formulation, self.safe_set(lap, form)))

    def safe_set(self, lap: LapResult, form: ConstraintForm) -> SafeSet:
        """A lap as a safe set, its extension included, with the form's tube."""
        return SafeSet.from_lap(lap.log.x, lap.log.u, lap.steps, self.waypoints,
                                margin=form.margin)

    def safe_set_history(self, formulation: LMPCFormulation, form: ConstraintForm,
                         laps: int = 1, rule: str = "last") -> SafeSetHistory:
        """The laps flown so far, each the safe set of the laps after it."""
        return SafeSetHistory(self, formulation, form, laps, rule)


class SafeSetHistory:
    """Each LMPC lap's step parameters from the laps flown before it (the LQR lap first).

    One lap from the last (the paper) is :class:`LMPCParameters` of the previous lap;
    otherwise :class:`MultiLapParameters` of :func:`pick_laps` of every lap so far.
    """

    def __init__(self, world: World, formulation: LMPCFormulation, form: ConstraintForm,
                 laps: int, rule: str) -> None:
        if laps < 1 or rule not in SAFE_SET_FROM:
            raise ConfigError(f"a safe set of {laps} lap(s) from the '{rule}' is none of "
                              f"1 or more from {', '.join(SAFE_SET_FROM)}")
        self.world, self.formulation, self.form = world, formulation, form
        self.laps, self.rule = laps, rule
        self.flown: list[SafeSet] = []

    def next(self, lap: LapResult) -> StepParameters:
        """The parameters of the lap after ``lap``, the latest flown."""
        if self.laps == 1 and self.rule == "last":
            return self.world.lmpc_parameters(self.formulation, lap, self.form)
        self.flown.append(self.world.safe_set(lap, self.form))
        chosen = pick_laps(self.flown, self.laps, self.rule)
        return self.world.along_the_plan(
            MultiLapParameters(self.formulation, chosen, self.world.K))
