"""The operating point a disturbance leaves behind: the equilibrium on the post-disturbance network.

A fault cleared by tripping a line, a line trip or a load step change the network for good, so
the machines settle at new rotor angles, flux linkages and exciter states, and a metric
measured about the pre-fault point (``y = 0``) never returns to zero: P(t) of eq. (23) keeps a
constant offset and the settling time is ``inf``. :func:`post_disturbance_equilibrium` computes
the new point, and :class:`MeasurementReference` is the measurement about which the evaluator
(:func:`toolbox.closedloop.evaluate_nonlinear`, ``EvaluationConfig.reference``) measures P(t),
the settling time and the SCS's P.

**The common mode.** The model has no governors and ``D = 0``, and the reduced network does
not depend on frequency, so a uniform change of speed is neutral: every machine may run at the
same speed ``1 + w_c`` for ever, its rotor angles turning together, and a change of the network
may leave a power imbalance ``sum (P_m - T_e)`` that nothing restores, so that the common speed
keeps changing at a constant rate ``a``. The post-disturbance "equilibrium" is therefore the
*relative* equilibrium: the steady motion in which

* every machine has the same speed (``omega_i = 1``, i.e. ``w_c = 0``, is taken: the common
  speed is not determined by the network and no metric depends on it) and the same
  acceleration ``d omega_i / dt = a`` (an unknown, solved for with the states);
* the rotor angles relative to the reference machine (generator 10) are constant;
* every other state is constant, except each PSS washout state, which follows the common speed
  ramp (``d x_w / dt = a``, its output then the constant ``K T_w a``).

That is ``f(x) = a e`` on every equation but the rotor angles', with ``e`` one on the speeds
and the washout states: ``n - n_mac`` equations in the ``n - n_mac - 1`` states that are not
speeds or the reference angle, plus ``a``. It is solved by Newton's method with a
finite-difference Jacobian from the pre-disturbance point, and, if that fails, from the end of
a run of the plant through the scenario (``fallback_t_end_s``). ``a`` is reported
(:attr:`PostDisturbanceEquilibrium.acceleration_pu_s`); it is zero when the disturbance leaves
the power balance unchanged.

The metrics treat the common mode as follows: P(t) removes the mean speed before it squares
the speeds (:mod:`toolbox.metrics`), so neither the common speed nor its drift enters P, with
either reference; the angles in P and the inter-area angle of the settling time are relative to
the reference machine, unaffected too; the peak ``|d omega|`` of the tables is the absolute
speed deviation (the common mode included).

The wide-area signal is zero at this point (``u_vref = 0``): it is the plant's own
post-disturbance equilibrium, the same for every controller, so that P about it compares
controllers on one footing (a controller that holds the system at another point, an angle
feedback answering the new angles, pays for that offset in P).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from toolbox.controllers import ControlAction, Controller, SwitchingControl
from toolbox.dynamics import PowerSystemModel
from toolbox.metrics import PIndexWeights, p_index
from toolbox.network import ReducedNetwork
from toolbox.nonlinear import REFERENCE_GEN, pmu_measurement, simulate_nonlinear
from toolbox.scenario import Scenario, network_configurations, reduce_configuration

__all__ = [
    "EquilibriumError",
    "MeasurementReference",
    "PostDisturbanceEquilibrium",
    "ReferencedSwitching",
    "measurement_reference",
    "post_disturbance_equilibrium",
    "referenced_controller",
    "relative_equilibrium",
]

FloatArray = NDArray[np.float64]

#: Newton stops when the largest residual of ``f(x) - a e`` is below this.
RESIDUAL_TOL = 1e-9
#: Finite-difference step of the Jacobian (relative to ``max(1, |z|)``).
FD_STEP = 1e-7


class EquilibriumError(RuntimeError):
    """Newton's method did not find the post-disturbance equilibrium."""


@dataclass(frozen=True)
class PostDisturbanceEquilibrium:
    """The relative equilibrium on the network a scenario leaves in force (module docstring).

    Attributes
    ----------
    x : ndarray, shape (n,)
        State (model layout); every speed 1 and generator 10's angle at its pre-disturbance
        value, so that the measurement's angles are relative.
    y : ndarray, shape (2 n_mac - 1,)
        Its PMU measurement (:func:`toolbox.nonlinear.pmu_measurement`): the relative-angle
        shifts from the pre-disturbance point (rad) and zero speeds.
    acceleration_pu_s : float
        Common acceleration ``a`` of the speeds (pu/s); 0 without a power imbalance.
    residual : float
        Largest ``|f(x) - a e|`` over the equations solved.
    iterations : int
        Newton iterations taken.
    network : str
        The final network (its events, as :class:`toolbox.scenario.NetworkConfiguration`
        describes them).
    t_from_s : float
        Time of the first event of the scenario (s): the reference applies from then on.
    """

    x: FloatArray
    y: FloatArray
    acceleration_pu_s: float
    residual: float
    iterations: int
    network: str
    t_from_s: float


def _index_sets(model: PowerSystemModel, ref: int) -> tuple[FloatArray, Any, Any]:
    g = model.layout.groups
    n = model.n_states
    delta = set(range(g["delta"].start, g["delta"].stop))
    omega = set(range(g["omega"].start, g["omega"].stop))
    unknown = np.array([i for i in range(n) if i not in omega and i != g["delta"].start + ref])
    equations = np.array([i for i in range(n) if i not in delta])
    e = np.zeros(n)
    e[list(omega)] = 1.0
    e[g["pss_w"]] = 1.0
    return e, unknown, equations


def relative_equilibrium(
    model: PowerSystemModel,
    network: ReducedNetwork,
    *,
    x_guess: ArrayLike | None = None,
    reference_gen: int = REFERENCE_GEN,
    max_iterations: int = 30,
    tol: float = RESIDUAL_TOL,
) -> tuple[FloatArray, float, float, int]:
    """The relative equilibrium of ``model`` on ``network`` (module docstring), by Newton.

    Parameters
    ----------
    model : PowerSystemModel
        The model (its PSS inside; ``u_vref = 0``, no noise).
    network : ReducedNetwork
        The network in force.
    x_guess : array_like, optional
        Starting point; default ``model.x0``. Its speeds are set to 1.
    reference_gen : int
        Machine whose angle is held (the measurement's reference).
    max_iterations : int
        Newton iterations allowed.
    tol : float
        Residual at which Newton stops.

    Returns
    -------
    x : ndarray
    acceleration_pu_s : float
    residual : float
    iterations : int

    Raises
    ------
    EquilibriumError
        When Newton does not reach ``tol`` (non-finite or singular steps included).
    """
    ref = [int(k) for k in model.case.machine.number].index(reference_gen)
    e, unknown, equations = _index_sets(model, ref)
    x = np.array(model.x0 if x_guess is None else x_guess, dtype=np.float64)
    x[model.layout.groups["omega"]] = 1.0
    z = np.concatenate([x[unknown], [0.0]])

    def residual(zz: FloatArray) -> FloatArray:
        xx = np.repeat(x[None, :], zz.shape[0], axis=0)
        xx[:, unknown] = zz[:, :-1]
        f = np.asarray(model.f(xx, network=network), dtype=np.float64)
        return (f - zz[:, -1:] * e[None, :])[:, equations]

    r = residual(z[None, :])[0]
    worst = float(np.abs(r).max())
    for it in range(max_iterations + 1):
        if worst < tol:
            x[unknown] = z[:-1]
            return x, float(z[-1]), worst, it
        if it == max_iterations or not math.isfinite(worst):
            break
        h = FD_STEP * np.maximum(1.0, np.abs(z))
        plus = z[None, :] + np.diag(h)
        minus = z[None, :] - np.diag(h)
        jac = ((residual(plus) - residual(minus)) / (2.0 * h[:, None])).T
        try:
            step = np.linalg.solve(jac, -r)
        except np.linalg.LinAlgError:
            break
        z = z + step
        r = residual(z[None, :])[0]
        worst = float(np.abs(r).max()) if np.all(np.isfinite(r)) else math.inf
    raise EquilibriumError(
        f"network: Newton's method did not find the relative equilibrium (largest residual "
        f"{worst:.3g} after {it} iterations, expected below {tol:g})"
    )


def post_disturbance_equilibrium(
    model: PowerSystemModel,
    scenario: Scenario,
    *,
    pst_compatible: bool = True,
    reference_gen: int = REFERENCE_GEN,
    fallback_t_end_s: float = 30.0,
) -> PostDisturbanceEquilibrium:
    """The equilibrium of ``model`` on the network ``scenario`` leaves in force.

    Parameters
    ----------
    model : PowerSystemModel
        The nonlinear model (its PSS inside).
    scenario : Scenario
        The disturbance; its final network is the one after the last event.
    pst_compatible : bool
        Switch the network as PST does (:func:`toolbox.scenario.network_configurations`).
    reference_gen : int
        Angle reference of the measurement.
    fallback_t_end_s : float
        If Newton fails from the pre-disturbance point, it starts again from the end of a run
        of the plant (no wide-area control) through the scenario this long (s).

    Returns
    -------
    PostDisturbanceEquilibrium
        For a scenario without events, the pre-disturbance point itself (``y = 0``).

    Raises
    ------
    EquilibriumError
        When neither start converges, or the final network cannot be solved.

    Examples
    --------
    >>> from toolbox.case import load_case
    >>> from toolbox.dynamics import build_model
    >>> from toolbox.scenario import load_scenario
    >>> model = build_model(load_case("new-england"))
    >>> eq = post_disturbance_equilibrium(model, load_scenario("paper-fault"))
    >>> bool(eq.residual < 1e-9), eq.network
    (True, 'fault at bus 3; bus-3 end of line 3-4 open; line 3-4 out, fault cleared')
    """
    configs = network_configurations(model, scenario, pst_compatible=pst_compatible)
    final = configs[-1][2]
    y_zero = np.zeros(2 * model.n_mac - 1)
    if not scenario.events or not final.changed:
        return PostDisturbanceEquilibrium(
            x=np.array(model.x0), y=y_zero, acceleration_pu_s=0.0, residual=0.0, iterations=0,
            network=final.description, t_from_s=0.0,
        )  # fmt: skip
    try:
        network = reduce_configuration(model, final)
    except np.linalg.LinAlgError as error:
        raise EquilibriumError(
            f"scenario: the final network of {scenario.name!r} cannot be solved ({error})"
        ) from None
    try:
        x, a, res, it = relative_equilibrium(model, network, reference_gen=reference_gen)
    except EquilibriumError:
        tr = simulate_nonlinear(model, scenario, t_end_s=max(fallback_t_end_s, scenario.t_end_s),
                                reference_gen=reference_gen)  # fmt: skip
        if tr.diverged:
            raise EquilibriumError(
                f"scenario: Newton failed from the pre-disturbance point of {scenario.name!r}, "
                f"and the plant's own run diverged ({tr.cause})"
            ) from None
        x, a, res, it = relative_equilibrium(model, network, x_guess=tr.x[-1],
                                             reference_gen=reference_gen)  # fmt: skip
    return PostDisturbanceEquilibrium(
        x=x,
        y=pmu_measurement(model, x, reference_gen=reference_gen),
        acceleration_pu_s=a,
        residual=res,
        iterations=it,
        network=final.description,
        t_from_s=float(scenario.events[0].t_s),
    )


@dataclass(frozen=True)
class MeasurementReference:
    """The measurement about which the metrics are taken: ``0`` (the pre-disturbance point)
    before ``t_from_s``, ``y_after`` from then on.

    Attributes
    ----------
    y_after : ndarray, shape (m,)
        Reference from ``t_from_s`` on (the post-disturbance equilibrium's ``y``).
    t_from_s : float
        When it takes over (s): the scenario's first event.
    """

    y_after: FloatArray
    t_from_s: float = 0.0

    def at(self, t_s: ArrayLike) -> FloatArray:
        """The reference at times ``t_s`` (shape ``t_s.shape + (m,)``)."""
        t = np.asarray(t_s, dtype=np.float64)
        after = (t >= self.t_from_s - 1e-9)[..., None]
        return np.where(after, self.y_after, 0.0)

    def deviation(self, t_s: ArrayLike, y: ArrayLike) -> FloatArray:
        """``y - reference(t)``."""
        return np.asarray(y, dtype=np.float64) - self.at(t_s)


def measurement_reference(eq: PostDisturbanceEquilibrium) -> MeasurementReference:
    """The :class:`MeasurementReference` of an equilibrium."""
    return MeasurementReference(y_after=np.asarray(eq.y, dtype=np.float64), t_from_s=eq.t_from_s)


@dataclass(frozen=True)
class ReferencedSwitching:
    """The SCS, eq. (22), with its P(t) measured about a :class:`MeasurementReference`.

    The inner controller still sees the measurement itself (its control law is unchanged);
    only the switching decision ``P(y - y_ref(t)) > threshold`` uses the reference, so that
    after a line trip the channel switches off once the swing about the new operating point
    has decayed.

    Attributes
    ----------
    scs : SwitchingControl
        The switching controller (its inner controller, threshold, weights, machines).
    reference : MeasurementReference
        The reference of its P.
    """

    scs: SwitchingControl
    reference: MeasurementReference = field(
        default_factory=lambda: MeasurementReference(np.zeros(0))
    )

    @property
    def actuated(self) -> tuple[int, ...]:
        """The inner controller's actuated machines."""
        return self.scs.actuated

    @property
    def name(self) -> str:
        """The SCS's label."""
        return self.scs.name

    @property
    def inner(self) -> SwitchingControl:
        """The wrapped SCS (through which the simulators reset a dynamic controller inside)."""
        return self.scs

    def __call__(self, t_s: float, y: FloatArray) -> ControlAction:
        """The inner action where ``P(y - y_ref(t)) > threshold``, zero elsewhere."""
        yy = np.asarray(y, dtype=np.float64)
        act = self.scs.inner(t_s, yy)
        dev = self.reference.deviation(t_s, yy) if self.reference.y_after.size else yy
        weights: PIndexWeights = self.scs.weights
        on = p_index(dev, n_mac=self.scs.n_mac, weights=weights) > self.scs.threshold
        u = np.where(on[..., None], act.u_pu, 0.0)
        return ControlAction(u_pu=u, wac_on=np.asarray(on), gain=act.gain)


def referenced_controller(
    controller: Controller | None, reference: MeasurementReference
) -> Controller | None:
    """``controller`` with an SCS's P taken about ``reference`` (others unchanged)."""
    if isinstance(controller, SwitchingControl):
        return ReferencedSwitching(controller, reference)
    return controller
