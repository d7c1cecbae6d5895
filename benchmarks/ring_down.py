"""Ring-down of the shaft's first bending mode: v0's Kelvin-Voigt damping against the modal damping floor.

For E = 10000 / 15000 / 25000 Pa and three damping models,

* ``kelvin_voigt`` (v0): joint damping ``c = 0.02 s * k`` only (``RobotConfig()``);
* ``modal`` (new): the same plus the modal floor zeta_n >= 0.05 (``RobotConfig().with_target_damping(0.05)``),
  and with zeta_n >= 0.1, the top of the assumed range;
* ``kv_tuned`` (option (b), rejected): Kelvin-Voigt alone with ``tau = 2 zeta / omega_1`` (zeta_1 = 0.05 too),

the physics (``EndoscopePhysics`` with the stomach at ``peristalsis_scale=0``) is given one cable command and
the tip's lateral position (y, the side C1 bends it to) is recorded for ``--duration`` seconds, one sample per
control period (60 ms). Three scenarios:

* ``free``: 10 mm insertion, settled; then C1 is pulled 2 mm at t = 0. The shaft hangs free in the guide tube
  (2 mm clearance) and the lumen: no contact at any time (the contact fraction column checks it).
* ``contact``: no insertion and C2 pulled 6 mm, so that the tip presses on the stomach's greater-curvature
  wall patch (and the shaft on the guide tube's mouth), settled 4 s; then C1 is pulled 1.5 mm at t = 0 (the tip
  slides sideways along the wall).
* ``contact, narrow lumen``: a narrowed, curved stomach (centreline radius 70 mm, lumen radius 10-11 mm,
  13 rings x 10 patches, the notes' contact-rich lumen approximated) with 40 mm of insertion, which presses the
  shaft and tip on the outer wall, settled 4 s; then C1 is pulled 1.5 mm at t = 0.

The record from t = 1 s on (after the 0.1 s cable slew, once the fast modes have died out) is fitted by
variable projection with a constant plus two damped sinusoids ``exp(-sigma_k t) (a_k cos w_k t + b_k sin w_k t)``
(the first mode and the second, which survives a few seconds under the weaker damping models): the slower one
gives the period ``2 pi / w_1`` and ``zeta_1 = sigma_1 / sqrt(sigma_1² + w_1²)``. A fit is taken as a ring when it
finds a decaying oscillation of at least 0.02 mm with a period shorter than the record; otherwise the row says
"no ring". The tip amplitude after T is ``max |y(t) - y_end|`` over ``t >= T`` (``y_end``: the fit's constant, or
the last sample when there is no ring), and the settling time is when the tip last leaves ``y_end ± 0.05 mm``.

A second table gives the fast response that a Jacobian probe sees: the tip's lateral motion 20 ms and 60 ms after
a 0.05 mm pull of C1 from rest (free, as a 0.05 probe action), per model.

These are physics numbers, not timings: one run per case, deterministic.

Run: ``.venv/bin/python benchmarks/ring_down.py`` (about half a minute; ``--plot`` also writes ring_down.png).
"""

from __future__ import annotations

import argparse
import datetime as dt
import math
import platform
import sys
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import mujoco
import numpy as np

from jedp.anatomies import Stomach, StomachConfig
from jedp.sim import EndoscopePhysics, RobotConfig, SimConfig

RESULTS = Path(__file__).resolve().parent / "results" / "ring_down.md"
MODULI = (10000.0, 15000.0, 25000.0)
TARGET_ZETA = 0.05
FIT_START_S = 1.0
#: Smallest oscillation amplitude (mm) a fit must find to count as a ring.
MIN_RING_MM = 0.02
SETTLE_BAND_MM = 0.05


def kv_tuned(cfg: RobotConfig, zeta: float = TARGET_ZETA) -> RobotConfig:
    """Option (b): Kelvin-Voigt damping alone with the time constant that gives the first mode ``zeta``."""
    omega_1 = cfg.bending_modes()[0][0]
    return replace(cfg, viscous_time_s=2.0 * zeta / omega_1)


MODELS: dict[str, Callable[[RobotConfig], RobotConfig]] = {
    "kelvin_voigt (v0)": lambda cfg: cfg,
    f"modal ζ≥{TARGET_ZETA:g} (new)": lambda cfg: cfg.with_target_damping(TARGET_ZETA),
    "modal ζ≥0.1 (top of the range)": lambda cfg: cfg.with_target_damping(0.1),
    "kv_tuned τ=2ζ/ω₁ (rejected)": kv_tuned,
}


@dataclass(frozen=True)
class Scenario:
    name: str
    insertion_mm: float
    hold_pulls_mm: tuple[float, float, float, float]
    """Cable pulls held before and after the command."""
    step_pulls_mm: tuple[float, float, float, float]
    """Cable pulls commanded at t = 0."""
    settle_s: float
    narrow: bool = False


SCENARIOS = (
    Scenario("free", 10.0, (0.0, 0.0, 0.0, 0.0), (2.0, 0.0, 0.0, 0.0), settle_s=1.0),
    Scenario("contact", 0.0, (0.0, 6.0, 0.0, 0.0), (1.5, 6.0, 0.0, 0.0), settle_s=4.0),
    Scenario("contact, narrow lumen", 40.0, (0.0, 0.0, 0.0, 0.0), (1.5, 0.0, 0.0, 0.0), settle_s=4.0, narrow=True),
)

#: The notes' contact-rich lumen, approximated with StomachConfig's fields (v1 defines its own).
NARROW_STOMACH = {
    "curvature_radius_mm": 70.0,
    "cardia_radius_mm": 10.0,
    "body_radius_mm": 11.0,
    "greater_curvature_bulge": 0.0,
    "n_rings": 13,
    "n_around": 10,
    "arc_length_mm": 143.0,
}


# ---------------------------------------------------------------- fitting
@dataclass(frozen=True)
class RingFit:
    period_s: float
    zeta: float
    offset_mm: float
    amplitude_mm: float
    """Amplitude of the first mode at the start of the fitted window."""
    rel_rms: float
    """Residual RMS over the signal's standard deviation."""
    rings: bool


def _basis(t: np.ndarray, params: np.ndarray) -> np.ndarray:
    cols = [np.ones_like(t)]
    for sigma, omega in params.reshape(-1, 2):
        e = np.exp(-sigma * t)
        cols += [e * np.cos(omega * t), e * np.sin(omega * t)]
    return np.stack(cols, axis=1)


def _project(t: np.ndarray, y: np.ndarray, params: np.ndarray) -> tuple[float, np.ndarray]:
    """Variable projection: the best linear coefficients for given decay rates and frequencies, and the cost."""
    basis = _basis(t, params)
    coef, *_ = np.linalg.lstsq(basis, y, rcond=None)
    r = y - basis @ coef
    return float(r @ r), coef


def _nelder_mead(f: Callable[[np.ndarray], float], x0: np.ndarray, step: np.ndarray, iters: int) -> np.ndarray:
    """A plain Nelder-Mead simplex (numpy only; scipy is not a dependency)."""
    pts = [x0.astype(float)] + [x0 + np.eye(len(x0))[i] * step[i] for i in range(len(x0))]
    vals = [f(p) for p in pts]
    for _ in range(iters):
        order = np.argsort(vals)
        pts, vals = [pts[i] for i in order], [vals[i] for i in order]
        centre = np.mean(pts[:-1], axis=0)
        xr = 2 * centre - pts[-1]
        fr = f(xr)
        if fr < vals[0]:
            xe = 3 * centre - 2 * pts[-1]
            fe = f(xe)
            pts[-1], vals[-1] = (xe, fe) if fe < fr else (xr, fr)
        elif fr < vals[-2]:
            pts[-1], vals[-1] = xr, fr
        else:
            xc = 0.5 * (centre + pts[-1])
            fc = f(xc)
            if fc < vals[-1]:
                pts[-1], vals[-1] = xc, fc
            else:
                pts = [pts[0] + 0.5 * (p - pts[0]) for p in pts]
                vals = [f(p) for p in pts]
    return pts[int(np.argmin(vals))]


def _peak_omega(t: np.ndarray, y: np.ndarray, above: float = 0.0) -> float:
    """Angular frequency of the largest spectral peak above ``above`` (zero-padded FFT)."""
    n = 16 * len(t)
    spectrum = np.abs(np.fft.rfft((y - y.mean()) * np.hanning(len(t)), n))
    omega = 2 * math.pi * np.fft.rfftfreq(n, t[1] - t[0])
    spectrum[omega <= max(above, omega[1])] = 0.0
    return float(omega[int(np.argmax(spectrum))])


def fit_ring_down(t: np.ndarray, y: np.ndarray, n_modes: int = 2) -> RingFit:
    """Fit ``c + sum_k exp(-sigma_k t)(a_k cos w_k t + b_k sin w_k t)`` (k <= n_modes) to a uniformly sampled record.

    The first mode is the slower of the fitted ones. A one-mode fit seeds it; the second mode is seeded at the
    residual's spectral peak above twice the first frequency and kept only if it lowers the residual.
    """
    t = np.asarray(t, float) - t[0]
    y = np.asarray(y, float)
    cost = lambda p: _project(t, y, p)[0]
    w0 = _peak_omega(t, y)
    best = None
    for z0 in (0.01, 0.05, 0.2):
        p = _nelder_mead(cost, np.array([z0 * w0, w0]), np.array([0.02 * w0 + 1e-3, 0.05 * w0]), 300)
        if best is None or cost(p) < cost(best):
            best = p
    if n_modes >= 2:
        _, coef = _project(t, y, best)
        w2 = _peak_omega(t, y - _basis(t, best) @ coef, above=2.0 * abs(best[1]))
        p0 = np.concatenate([best, [0.1 * w2, w2]])
        p = _nelder_mead(cost, p0, np.array([0.02 * w0 + 1e-3, 0.02 * w0, 0.05 * w2, 0.05 * w2]), 800)
        if cost(p) < cost(best):
            best = p
    v, coef = _project(t, y, best)
    modes = best.reshape(-1, 2)
    k = int(np.argmin(np.abs(modes[:, 1])))
    sigma, omega = modes[k, 0], abs(modes[k, 1])
    amplitude = float(np.hypot(coef[1 + 2 * k], coef[2 + 2 * k]))
    zeta = float(sigma / math.hypot(sigma, omega)) if omega > 0 else 1.0
    period = 2 * math.pi / omega if omega > 0 else math.inf
    rel_rms = math.sqrt(v / len(t)) / (float(np.std(y)) + 1e-30)
    rings = bool(0.0 <= zeta < 0.7 and period < 0.8 * t[-1] and amplitude >= MIN_RING_MM and rel_rms < 0.3)
    return RingFit(period, zeta, float(coef[0]), amplitude, rel_rms, rings)


# ---------------------------------------------------------------- simulation
@dataclass(frozen=True)
class RingDown:
    t_s: np.ndarray
    """Time since the command (s), one sample per control period."""
    tip_y_mm: np.ndarray
    contact_fraction: float
    speed_at_command_mm_s: float
    fit: RingFit

    @property
    def y_end_mm(self) -> float:
        return self.fit.offset_mm if self.fit.rings else float(self.tip_y_mm[-1])

    def amplitude_after(self, t_s: float) -> float:
        return float(np.abs(self.tip_y_mm[self.t_s >= t_s] - self.y_end_mm).max())

    def settling_time(self, band_mm: float = SETTLE_BAND_MM) -> float:
        """When the tip last leaves ``y_end ± band`` (inf if it is outside at the end of the record)."""
        outside = np.flatnonzero(np.abs(self.tip_y_mm - self.y_end_mm) > band_mm)
        if outside.size == 0:
            return 0.0
        if outside[-1] == len(self.t_s) - 1:
            return math.inf
        return float(self.t_s[outside[-1] + 1])


def make_physics(cfg: RobotConfig, scenario: Scenario) -> EndoscopePhysics:
    if scenario.narrow:
        stomach = Stomach(StomachConfig(peristalsis_scale=0.0, **NARROW_STOMACH))
        cfg = replace(cfg, insertion_max_mm=110.0)
    else:
        stomach = Stomach(StomachConfig(peristalsis_scale=0.0))
    return EndoscopePhysics(cfg, stomach, SimConfig())


def ring_down(cfg: RobotConfig, scenario: Scenario = SCENARIOS[0], duration_s: float = 20.0) -> RingDown:
    """Settle in ``scenario``'s pose, command its cable step at t = 0, record and fit the tip's y."""
    phys = make_physics(cfg, scenario)
    period = phys.sim_cfg.control_period_s
    phys.set_actuation(np.array(scenario.hold_pulls_mm), scenario.insertion_mm)
    for _ in range(round(scenario.settle_s / period)):
        if not phys.step():
            raise RuntimeError(f"unstable while settling: {phys.unstable_reason}")
    speed = float(np.linalg.norm(phys.tip_vel_mm_s))
    phys.set_actuation(np.array(scenario.step_pulls_mm), scenario.insertion_mm)
    n = round(duration_s / period)
    t, y, contact = np.empty(n), np.empty(n), np.empty(n, bool)
    t0 = phys.data.time
    for i in range(n):
        if not phys.step():
            raise RuntimeError(f"unstable: {phys.unstable_reason}")
        t[i] = phys.data.time - t0
        y[i] = phys.tip_pos_mm[1]
        contact[i] = phys.in_contact
    window = t >= FIT_START_S
    return RingDown(t, y, float(contact.mean()), speed, fit_ring_down(t[window], y[window]))


def probe_response_um(cfg: RobotConfig, pull_mm: float = 0.05) -> tuple[float, float]:
    """Tip's lateral motion (µm) 20 ms and 60 ms after a ``pull_mm`` pull of C1 from rest (initial pose, free)."""
    phys = make_physics(cfg, SCENARIOS[0])
    y0 = phys.tip_pos_mm[1]
    phys.set_actuation(np.array([pull_mm, 0.0, 0.0, 0.0]), 0.0)
    steps_20ms = round(0.02 / phys.sim_cfg.timestep_s)
    phys.step(steps_20ms)
    y20 = phys.tip_pos_mm[1]
    phys.step(2 * steps_20ms)
    return (y20 - y0) * 1e3, (phys.tip_pos_mm[1] - y0) * 1e3


# ---------------------------------------------------------------- report
def _machine() -> str:
    from jedp.runs.machine import machine_info

    info = machine_info()
    return (
        f"{platform.platform()}, {info['cpu']}, {info['cores']} CPUs, Python {sys.version.split()[0]}, "
        f"MuJoCo {mujoco.__version__}, numpy {np.__version__}"
    )


def _fmt_time(x: float, duration: float) -> str:
    return f"> {duration:g}" if math.isinf(x) else f"{x:.2f}"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0, help="seconds recorded after the command")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--plot", action="store_true", help="also write the free ring-downs to ring_down.png")
    args = parser.parse_args(argv)

    h = SimConfig().timestep_s
    rows, curves, speeds, in_contact = [], {}, {}, []
    for scenario in SCENARIOS:
        for name, make in MODELS.items():
            for E in MODULI:
                cfg = make(RobotConfig(young_modulus=E))
                omega_1 = cfg.bending_modes()[0][0]
                design = cfg.bending_damping_ratios()[0]
                rd = ring_down(cfg, scenario, args.duration)
                f = rd.fit
                if scenario.name == "free":
                    curves[name, E] = rd
                else:
                    in_contact.append(rd)
                speeds[scenario.name] = max(speeds.get(scenario.name, 0.0), rd.speed_at_command_mm_s)
                rows.append(
                    "| "
                    + " | ".join(
                        [
                            scenario.name,
                            name,
                            f"{E:.0f}",
                            f"{2 * math.pi / omega_1:.2f}",
                            f"{f.period_s:.2f}" if f.rings else "no ring",
                            f"{f.zeta:.3f}" if f.rings else "—",
                            f"{design:.3f} / {design + omega_1 * h / 2:.3f}",
                            f"{rd.amplitude_after(2.0):.3f}",
                            f"{rd.amplitude_after(8.0):.3f}",
                            _fmt_time(rd.settling_time(), args.duration),
                            f"{rd.contact_fraction:.2f}",
                            f"{f.rel_rms:.3f}" if f.rings else "—",
                        ]
                    )
                    + " |"
                )
                print(rows[-1], flush=True)

    probe_rows = []
    for name, make in MODELS.items():
        cells = []
        for E in MODULI:
            d20, d60 = probe_response_um(make(RobotConfig(young_modulus=E)))
            cells.append(f"{d20:.1f} / {d60:.1f}")
        probe_rows.append(f"| {name} | " + " | ".join(cells) + " |")

    command = " ".join(["python", "benchmarks/ring_down.py", *(sys.argv[1:] if argv is None else argv)])
    lines = [
        "# Ring-down of the shaft's first bending mode",
        "",
        f"Machine: {_machine()}. Date: {dt.datetime.now(dt.UTC):%Y-%m-%d %H:%M} UTC.",
        f"Command: `{command}` (from the repository root, in the project's venv).",
        "",
        "Physics numbers, not timings: one deterministic run per case. Stomach at `peristalsis_scale=0`,"
        f" control period 60 ms, `discrete` integrator at h = {h * 1e3:g} ms. See the script's docstring for the"
        " scenarios, the fit and the columns.",
        "",
        "* T₁ chain: period of the first bending mode of the bare clamped chain (`RobotConfig.bending_modes`).",
        "* ζ₁ design / + ω₁h/2: the model's design ratio (`RobotConfig.bending_damping_ratios()[0]`), and the same"
        " plus the discrete integrator's numerical damping ω₁h/2, which is what a ring-down should measure.",
        f"* amplitude after T: max |y − y_end| over t ≥ T after the command; settles: the tip stays within"
        f" ±{SETTLE_BAND_MM} mm of y_end from then on; contact: fraction of control periods with a contact.",
        "* Tip speed when the step is commanded (the settled start), largest over models and moduli: "
        + ", ".join(f"{k} {v:.3f} mm/s" for k, v in speeds.items())
        + ".",
        "",
        "| scenario | model | E (Pa) | T₁ chain (s) | period (s) | ζ₁ measured | ζ₁ design / + ω₁h/2 |"
        " amplitude after 2 s (mm) | after 8 s (mm) | settles (s) | contact | fit rel. RMS |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
        *rows,
        "",
        "## Fast response (what a Jacobian probe sees)",
        "",
        "Tip motion towards +y (µm) 20 ms / 60 ms after C1 is pulled 0.05 mm from rest (free, initial pose).",
        "",
        "| model | " + " | ".join(f"E = {E:.0f}" for E in MODULI) + " |",
        "|---|" + "---:|" * len(MODULI),
        *probe_rows,
        "",
        "## Reading",
        "",
        *_reading(curves, in_contact, args.duration),
        "",
    ]
    if args.plot:
        png = args.out.with_suffix(".png")
        _plot(curves, png)
        lines += [f"![free ring-downs]({png.name})", ""]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines))
    print(f"wrote {args.out}")


def _reading(curves: dict[tuple[str, float], RingDown], in_contact: list[RingDown], duration: float) -> list[str]:
    """A few sentences computed from the results (so they stay true when the script is rerun)."""
    v0, new = next(iter(MODELS)), list(MODELS)[1]
    zetas = [curves[new, E].fit.zeta for E in MODULI]
    zetas_v0 = [curves[v0, E].fit.zeta for E in MODULI]
    ratio = lambda t, E: curves[new, E].amplitude_after(t) / curves[v0, E].amplitude_after(t)
    drop = {t: [1 - ratio(t, E) for E in MODULI] for t in (2, 8)}
    # What the first mode alone loses in 2 s at the design ratio.
    lost = [1 - math.exp(-TARGET_ZETA * RobotConfig(young_modulus=E).bending_modes()[0][0] * 2.0) for E in MODULI]
    settle = max(rd.settling_time() for rd in in_contact)
    amp = max(rd.amplitude_after(2.0) for rd in in_contact)
    return [
        f"* Free, the new model's first mode rings with ζ₁ = {min(zetas):.3f}-{max(zetas):.3f} (design 0.05 plus the"
        f" integrator's ω₁h/2) at an unchanged period; v0's is {min(zetas_v0):.3f}-{max(zetas_v0):.3f}.",
        f"* That cuts the tip's swing after 2 s by only {100 * min(drop[2]):.0f}-{100 * max(drop[2]):.0f} % and after"
        f" 8 s by {100 * min(drop[8]):.0f}-{100 * max(drop[8]):.0f} %: a 3-5 s mode with ζ = {TARGET_ZETA:g} loses"
        f" only 1 - exp(-2 s · ζω₁) = {100 * min(lost):.0f}-{100 * max(lost):.0f} % of its amplitude in 2 s. Even"
        " ζ = 0.1, the top of the assumed range, leaves"
        " most of it at 2 s, so probing a Jacobian right after a large move still sees the swing.",
        f"* In contact no model rings: the wall and the guide tube's mouth stop the swing, the tip stays within"
        f" ±{SETTLE_BAND_MM} mm of its end position after at most {_fmt_time(settle, duration)} s, and moves at most"
        f" {amp:.3f} mm after 2 s.",
        "* Option (b) damps the first mode like the new model but slows the fast cable response (the 20 ms column"
        " above); the modal floor leaves it as in v0.",
    ]


def _plot(curves: dict[tuple[str, float], RingDown], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(MODULI), 1, figsize=(8, 2.4 * len(MODULI)), sharex=True)
    for ax, E in zip(axes, MODULI, strict=True):
        for name in MODELS:
            rd = curves[name, E]
            # Dashed: option (b) lies on top of the modal floor for the first mode.
            style = "--" if name.startswith("kv_tuned") else "-"
            ax.plot(rd.t_s, rd.tip_y_mm - rd.y_end_mm, style, label=name, lw=1.2)
        ax.set_ylabel("tip y − y_end (mm)")
        ax.set_title(f"E = {E:.0f} Pa, free, after a 2 mm pull of C1", fontsize=9)
        ax.axhline(0.0, color="0.7", lw=0.6)
        ax.set_ylim(-2.5, 2.5)
    axes[0].legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("time after the command (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
