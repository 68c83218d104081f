"""The DyRET simulator: a trotting quadruped on six terrains, as its foot sensors and IMU see it.

Not a rigid-body simulation: each foot's stance is a loading curve shaped by the terrain (rise
time from stiffness, impact ringing from damping, sinkage, stick-slip in the shear forces, surface
roughness), the IMU sees the sum of the foot forces over the body mass plus body sway. Every
terrain parameter and every sensor gain and bias varies from trial to trial, so dirt, mulch and
gravel overlap in amplitude; what tells them apart lies mostly in the time course of each step.
Deterministic for a given seed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

DYRET_FEET = ("fl", "fr", "br", "bl")  # the source names of the feet in config/robots/dyret.yaml


TERRAINS = ("concrete", "grass", "gravel", "mulch", "dirt", "sand")
# QCAT's six speeds: step frequency (Hz) x step length (m), numbered 1..6 as in the dataset.
SPEEDS = {
    1: (0.125, 0.08),
    2: (0.125, 0.12),
    3: (0.1875, 0.08),
    4: (0.1875, 0.12),
    5: (0.25, 0.08),
    6: (0.25, 0.12),
}
RATE_HZ = 100.0
MASS_KG = 5.0
G = 9.81

# rise: loading time constant (s); ring: impact ringing (Hz); decay: ringing decay (s); impact:
# impact amplitude (x foot load); rough: roughness amplitude (x load); rough_hz: its frequency band;
# slip: stick-slip events per second of stance; mu: shear/normal ratio; sink: extra load ramp over
# stance from sinkage; sway: body sway gain.
_TERRAIN_PARAMS: dict[str, dict[str, float]] = {
    "concrete": dict(
        rise=0.02,
        ring=16.0,
        decay=0.05,
        impact=0.45,
        rough=0.3,
        rough_hz=30.0,
        slip=0.2,
        mu=0.55,
        sink=0.00,
        sway=1.00,
    ),
    "grass": dict(
        rise=0.075, ring=6.0, decay=0.10, impact=0.30, rough=0.3, rough_hz=8.0, slip=0.4, mu=0.45, sink=0.05, sway=1.20
    ),
    "gravel": dict(
        rise=0.035,
        ring=12.5,
        decay=0.06,
        impact=0.36,
        rough=0.3,
        rough_hz=23.0,
        slip=1.2,
        mu=0.45,
        sink=0.09,
        sway=1.15,
    ),
    "mulch": dict(
        rise=0.06, ring=8.0, decay=0.08, impact=0.34, rough=0.3, rough_hz=12.0, slip=1.0, mu=0.45, sink=0.11, sway=1.18
    ),
    "dirt": dict(
        rise=0.045,
        ring=10.0,
        decay=0.07,
        impact=0.35,
        rough=0.3,
        rough_hz=17.0,
        slip=1.1,
        mu=0.47,
        sink=0.10,
        sway=1.17,
    ),
    "sand": dict(
        rise=0.12, ring=4.0, decay=0.14, impact=0.25, rough=0.3, rough_hz=4.0, slip=1.6, mu=0.40, sink=0.25, sway=1.35
    ),
}
# Between trials, amplitudes vary a lot (so they overlap between terrains) and time constants and
# frequencies little (so the time course of a step still tells the terrain).
TRIAL_VARIATION = {"rise": 0.04, "ring": 0.03, "decay": 0.04, "rough_hz": 0.03}
AMPLITUDE_VARIATION = 0.12
# log-normal spread of every terrain parameter between trials
STEP_VARIATION = 0.05  # and between steps of one trial
DUTY = 0.65


@dataclass
class Recording:
    """One simulated walk: sensor samples with stamps, and the ground truth per FL step."""

    imu_t: np.ndarray  # (N,) header stamps, s
    imu: np.ndarray  # (N, 10): quaternion xyzw, angular velocity, linear acceleration
    foot_t: dict[str, np.ndarray]  # foot -> (N,) stamps
    foot: dict[str, np.ndarray]  # foot -> (N, 3) force xyz in N
    step_t: np.ndarray  # (S,) FL touchdown times (ground-truth step starts)
    step_terrain: list[str]  # (S,) terrain of each step
    end_t: float  # end of the last step


def _lognormal(rng: np.random.Generator, sigma: float, size: int | None = None) -> np.ndarray:
    return np.exp(rng.normal(0.0, sigma, size))


def simulate(terrains: list[str], speed: int, seed: int, t0: float = 1000.0, warmup_s: float = 2.0) -> Recording:
    """Simulate consecutive steps, one terrain each (one trial: all the same terrain)."""
    for t in terrains:
        if t not in _TERRAIN_PARAMS:
            raise ValueError(f"unknown terrain {t!r}; known: {list(TERRAINS)}")
    if speed not in SPEEDS:
        raise ValueError(f"unknown speed {speed}; known: {sorted(SPEEDS)}")
    rng = np.random.default_rng(seed)
    freq, length = SPEEDS[speed]
    period = 1.0 / freq
    n_steps = len(terrains)

    # Trial-level variation: terrain parameters, payload, sensor gains and biases, slope, heading.
    trial_mult = {
        t: {k: float(_lognormal(rng, TRIAL_VARIATION.get(k, AMPLITUDE_VARIATION))) for k in p}
        for t, p in _TERRAIN_PARAMS.items()
    }
    mass = MASS_KG * float(_lognormal(rng, 0.04))
    gain = {f: float(_lognormal(rng, 0.05)) for f in DYRET_FEET}
    bias = {f: rng.normal(0.0, [0.3, 0.3, 0.6]) for f in DYRET_FEET}
    imu_bias = np.concatenate([rng.normal(0, 0.01, 3), rng.normal(0, 0.15, 3)])
    slope = rng.normal(0.0, 0.03, 2)  # roll, pitch of the ground (rad)
    heading = rng.uniform(-np.pi, np.pi)

    # Step timing: FL touchdowns with period jitter.
    periods = period * _lognormal(rng, 0.015, n_steps)
    step_t = t0 + warmup_s + np.concatenate([[0.0], np.cumsum(periods[:-1])])
    end_t = float(step_t[-1] + periods[-1])
    params = []
    for terr in terrains:
        base = _TERRAIN_PARAMS[terr]
        params.append({p: base[p] * trial_mult[terr][p] * float(_lognormal(rng, STEP_VARIATION)) for p in base})

    n = int(np.floor((end_t + 0.5 - t0) * RATE_HZ))
    grid = t0 + np.arange(n) / RATE_HZ
    imu_t = grid + rng.normal(0.0, 0.0005, n)
    load = mass * G / 2.0  # each foot of a diagonal pair carries about half the weight

    def terrain_at(t: float) -> dict[str, float]:
        k = int(np.clip(np.searchsorted(step_t, t, side="right") - 1, 0, n_steps - 1))
        return params[k]

    # Stances of each foot: diagonal pairs (fl, br) and (fr, bl) in antiphase.
    phase = {"fl": 0.0, "br": 0.02, "fr": 0.5, "bl": 0.52}
    total = np.zeros((n, 3))
    foot_t: dict[str, np.ndarray] = {}
    foot_v: dict[str, np.ndarray] = {}
    true_at_grid: dict[str, np.ndarray] = {}
    impact_v = 4.0 * length * freq / 0.03  # touchdown speed relative to the slowest gait
    for foot in DYRET_FEET:
        offset = rng.uniform(0.001, 0.008)
        ft = grid + offset + rng.normal(0.0, 0.0005, n)
        starts = np.concatenate([step_t[:1] - period, step_t, [end_t]]) + phase[foot] * period
        starts = starts[(starts > t0 - period) & (starts < end_t + 0.5)]
        f_at = np.zeros((n, 3))
        f_grid = np.zeros((n, 3))
        for td in starts:
            p = terrain_at(td + 0.5 * DUTY * period)
            stance = DUTY * period * float(_lognormal(rng, 0.01))
            stance_seed = int(rng.integers(2**32))
            for times, out in ((ft, f_at), (grid, f_grid)):
                _stance_force(out, times, td, stance, p, load, impact_v, length, stance_seed)
        foot_t[foot] = ft
        true_at_grid[foot] = f_grid
        total += f_grid
        meas = f_at * gain[foot] + bias[foot] + rng.normal(0.0, 0.25, (n, 3))
        foot_v[foot] = meas
    # IMU: specific force = sum of foot forces / mass (body frame), gravity through the body tilt.
    step_of = np.clip(np.searchsorted(step_t, grid, side="right") - 1, 0, n_steps - 1)
    sway = np.array([p["sway"] for p in params])[step_of]
    w = 2 * np.pi * freq
    roll = slope[0] + 0.02 * sway * np.sin(w * grid + 0.3) + 0.004 * rng.standard_normal() * np.sin(0.1 * grid)
    pitch = slope[1] + 0.015 * sway * np.sin(2 * w * grid) + 0.01 * (sway - 1.0)
    yaw = heading + 0.002 * np.cumsum(rng.normal(0, 1, n)) / np.sqrt(RATE_HZ)
    acc = total / mass
    # load sharing between the pairs keeps the mean specific force at g; what is left is the ripple
    acc[:, 2] = G + 0.35 * (acc[:, 2] - float(np.mean(acc[:, 2])))
    acc[:, 0] += G * np.sin(pitch)
    acc[:, 1] -= G * np.sin(roll)
    gyro = np.stack([np.gradient(roll, grid), np.gradient(pitch, grid), np.gradient(yaw, grid)], axis=1)
    gyro += 0.02 * np.gradient(acc, grid, axis=0)[:, [1, 0, 2]] / G  # impacts shake the body
    quat = _euler_to_quat(roll, pitch, yaw)
    imu = np.concatenate(
        [
            quat + rng.normal(0, 0.0005, (n, 4)),
            gyro + imu_bias[:3] + rng.normal(0, 0.005, (n, 3)),
            acc + imu_bias[3:] + rng.normal(0, 0.05, (n, 3)),
        ],
        axis=1,
    )
    quat_norm = np.linalg.norm(imu[:, :4], axis=1, keepdims=True)
    imu[:, :4] /= quat_norm
    return Recording(imu_t, imu, foot_t, foot_v, step_t, list(terrains), end_t)


def _stance_force(
    out: np.ndarray,
    times: np.ndarray,
    td: float,
    stance: float,
    p: dict[str, float],
    load: float,
    impact_v: float,
    length: float,
    rng_seed: int,
) -> None:
    """Add one stance of one foot, evaluated at ``times``, to ``out`` (N, 3)."""
    tail = 6 * p["rise"] + 0.05
    lo, hi = np.searchsorted(times, [td, td + stance + tail])
    if hi <= lo:
        return
    rng = np.random.default_rng(rng_seed)
    s = times[lo:hi] - td
    u = np.clip(s / stance, 0.0, 1.0)
    rise = 1.0 - np.exp(-s / p["rise"])
    fz = load * rise * (1.0 + p["sink"] * u)
    after = s > stance
    fz_end = load * (1.0 - np.exp(-stance / p["rise"])) * (1.0 + p["sink"])
    fz[after] = fz_end * np.exp(-(s[after] - stance) / (0.6 * p["rise"]))
    env = np.where(after, np.exp(-(s - stance) / (0.6 * p["rise"])), 1.0)
    fz += load * p["impact"] * impact_v * np.exp(-s / p["decay"]) * np.sin(2 * np.pi * p["ring"] * s)
    # roughness: a few sinusoids in the terrain's band, random phases
    freqs = p["rough_hz"] * rng.uniform(0.8, 1.25, 4)
    phases = rng.uniform(0, 2 * np.pi, 4)
    rough = np.sin(2 * np.pi * freqs[:, None] * s[None, :] + phases[:, None]).sum(axis=0) / 2.0
    fz += load * p["rough"] * rough * env * rise
    # shear: propulsion profile, braking then pushing, scaled by step length; stick-slip drops
    fx = p["mu"] * fz * (length / 0.1) * np.sin(2 * np.pi * (u - 0.25)) * 0.5
    fy = 0.15 * p["mu"] * fz * np.sin(np.pi * u)
    n_slip = rng.poisson(p["slip"] * stance)
    for ts in rng.uniform(0, stance, n_slip):
        drop = np.where(s >= ts, np.exp(-(s - ts) / 0.05), 0.0) * rng.uniform(0.3, 0.7)
        fx *= 1.0 - drop
        fy += load * 0.1 * drop * rng.choice([-1, 1])
        fz -= load * 0.08 * drop
    out[lo:hi, 0] += fx
    out[lo:hi, 1] += fy
    out[lo:hi, 2] += np.maximum(fz, 0.0)


def _euler_to_quat(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.stack(
        [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ],
        axis=1,
    )


def write_bag(rec: Recording, path: str | Path, storage: str = "mcap", seed: int = 0) -> None:
    """Write a recording as DyRET would record it, plus the ground truth on GROUND_TRUTH_TOPIC."""
    from ..core.robots import robot_spec
    from .bags import GROUND_TRUTH_TOPIC, BagWriter, header, imu_msg, wrench_msg

    spec = robot_spec("dyret")  # the topics
    rng = np.random.default_rng(seed)
    with BagWriter(path, storage) as bag:
        for foot in DYRET_FEET:
            topic = spec.source(foot).topic
            frame = f"{foot}_foot"
            lat = rng.uniform(0.0005, 0.003, len(rec.foot_t[foot]))
            for t, f, d in zip(rec.foot_t[foot], rec.foot[foot], lat):
                bag.add(topic, t + d, wrench_msg(float(t), f, frame))
        lat = rng.uniform(0.0005, 0.002, len(rec.imu_t))
        for t, v, d in zip(rec.imu_t, rec.imu, lat):
            bag.add(spec.source("imu").topic, t + d, imu_msg(float(t), v[:4], v[4:7], v[7:10]))
        for t, terrain in zip(rec.step_t, rec.step_terrain):
            bag.add(GROUND_TRUTH_TOPIC, float(t), header(float(t), terrain))


def trial_seed(seed: int, terrain: str, speed: int, trial: int) -> int:
    return seed * 1_000_003 + TERRAINS.index(terrain) * 10_007 + speed * 1_009 + trial


def simulate_dataset(
    out: str | Path,
    terrains: list[str] | None = None,
    speeds: list[int] | None = None,
    trials: int = 10,
    steps: int = 8,
    seed: int = 0,
    storage: str = "mcap",
    progress: bool = True,
) -> list[Path]:
    """One bag per trial under ``out`` and ``out/labels.yaml``; QCAT-sized by default."""
    from tqdm import tqdm

    from ..files import staged_folder
    from .bags import labels_to_keep, refuse_taken_names, write_labels_file

    out = Path(out)
    terrains = list(terrains or TERRAINS)
    speeds = list(speeds or SPEEDS)
    jobs = [(t, s, k) for t in terrains for s in speeds for k in range(trials)]
    refuse_taken_names(out, [f"{t}_s{s}_t{k:02d}" for t, s, k in jobs])
    labels = labels_to_keep(out, "dyret")
    with staged_folder(out) as stage:
        for terrain, speed, k in tqdm(jobs, desc="simulate", unit="bag", disable=not progress, leave=False):
            name = f"{terrain}_s{speed}_t{k:02d}"
            s = trial_seed(seed, terrain, speed, k)
            write_bag(simulate([terrain] * steps, speed, s), stage / name, storage, seed=s)
            labels[name] = terrain
        write_labels_file(stage, labels, robot="dyret")
    return [out / f"{t}_s{s}_t{k:02d}" for t, s, k in jobs]


def simulate_walk(
    out: str | Path, terrains: list[str], steps: int, speed: int = 5, seed: int = 0, storage: str = "mcap"
) -> Path:
    """One bag in which the robot walks ``steps`` steps on each terrain in turn (labels on the topic)."""
    seq = [t for t in terrains for _ in range(steps)]
    rec = simulate(seq, speed, seed)
    write_bag(rec, out, storage, seed=seed)
    return Path(out)
