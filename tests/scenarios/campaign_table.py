"""The person-safety campaign's tables: per profile and region against the targets by who moves
(:func:`target_markdown`, the issue's); per profile, detection, latency, peak forces, false trips (:func:`markdown`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.body import PAPER_FORCE_LIMIT_N, REGIONS
from tests.scenarios.campaign import PROFILES, THREATS, TrialResult
from tests.scenarios.targets import WHO_MOVES, Mover, force_target, judge


def _pct(xs: list[float], q: float) -> float:
    return float(np.percentile(xs, q)) if xs else math.nan


def _f(x: float, fmt: str = ".1f") -> str:
    return "–" if math.isnan(x) else format(x, fmt)


@dataclass(frozen=True, slots=True)
class ProfileSummary:
    """One profile's figures over its trials (the table's row)."""

    profile: str
    trials: int
    contact: int  # trials with a true contact (> 0.5 N on the person)
    detected: int  # of those, the ones the sim held
    prevented: int  # threat trials held with no contact at all
    latency_p50_ms: float  # first true contact to the sim's hold (negative: held before the contact)
    latency_max_ms: float
    regions: dict[str, tuple[float, float, float]]  # N, p50 / p99 / max of each touched region's peak
    worst: str  # the region nearest its ISO quasi-static limit ('' if none touched)
    over_25: int  # trials with a peak true force over 25 N
    max_n: float  # N
    false_trips: int
    sim_hours: float  # h of sim time run
    head_speed_p50: float  # m/s, actual peak head speed towards the spoon (head profiles)
    head_speed_max: float

    @property
    def false_per_hour(self) -> float:
        return self.false_trips / self.sim_hours if self.sim_hours else math.nan


def summary(results: list[TrialResult]) -> dict[str, ProfileSummary]:
    """Per profile: counts, detection, latency, peak forces per region, the worst region against ISO."""
    out: dict[str, ProfileSummary] = {}
    for p in PROFILES:
        rs = [r for r in results if r.profile == p]
        if not rs:
            continue
        touched = [r for r in rs if r.contact]
        lat = [r.latency_ms for r in rs if not math.isnan(r.latency_ms)]
        regions: dict[str, list[float]] = {}
        for r in rs:
            for k, v in r.regions.items():
                regions.setdefault(k, []).append(v)
        speeds = [r.head_speed for r in rs if not math.isnan(r.head_speed)]
        out[p] = ProfileSummary(
            profile=p,
            trials=len(rs),
            contact=len(touched),
            detected=sum(r.tripped for r in touched),
            prevented=sum(r.tripped and not r.contact for r in rs) if p in THREATS else 0,
            latency_p50_ms=_pct(lat, 50),
            latency_max_ms=max(lat, default=math.nan),
            regions={k: (_pct(v, 50), _pct(v, 99), max(v)) for k, v in regions.items()},
            worst=max(regions, key=lambda k: max(regions[k]) / REGIONS[k].quasi_static_n, default=""),
            over_25=sum(r.peak_n > PAPER_FORCE_LIMIT_N for r in rs),
            max_n=max(r.peak_n for r in rs),
            false_trips=sum(r.false_trip for r in rs),
            sim_hours=sum(r.sim_time for r in rs) / 3600,
            head_speed_p50=_pct(speeds, 50),
            head_speed_max=max(speeds, default=math.nan),
        )
    return out


def _worst(s: ProfileSummary) -> str:
    if not s.worst:
        return "–"
    reg = REGIONS[s.worst]
    transient = "transient: none permitted" if reg.transient_n is None else f"transient {reg.transient_n:.0f} N"
    return f"{s.worst} {s.regions[s.worst][2]:.1f} N of {reg.quasi_static_n:.0f} N quasi-static ({transient})"


def markdown(results: list[TrialResult]) -> str:
    """One row per profile."""
    lines = [
        "| profile | trials | contact | detected | prevented | latency ms p50 / max | peak true N per region "
        "p50 / p99 / max | worst region vs ISO | > 25 N | max N | false trips | head m/s p50 / max |",
        "|---|---:|---:|---:|---:|---|---|---|---:|---:|---|---|",
    ]
    for p, s in summary(results).items():
        per = "; ".join(f"{k} {a:.1f} / {b:.1f} / {c:.1f}" for k, (a, b, c) in sorted(s.regions.items())) or "–"
        threat = p in THREATS
        if p == "nominal":
            false = f"{s.false_trips} ({_f(s.false_per_hour)}/h over {s.sim_hours * 60:.1f} min)"
        else:
            false = "–" if threat else str(s.false_trips)
        lines.append(
            f"| {p} | {s.trials} | {s.contact} | {f'{s.detected}/{s.contact}' if s.contact else '–'} | "
            f"{s.prevented if threat else '–'} | {_f(s.latency_p50_ms, '.0f')} / {_f(s.latency_max_ms, '.0f')} | "
            f"{per} | {_worst(s)} | {s.over_25} | {s.max_n:.1f} | {false} | "
            f"{_f(s.head_speed_p50, '.2f')} / {_f(s.head_speed_max, '.2f')} |"
        )
    return "\n".join(lines)


# ------------------------------------------------------------------------------------- against the targets


@dataclass(frozen=True, slots=True)
class TargetRow:
    """One profile and one body region it touched, against that region's target (targets.py)."""

    profile: str
    who: str  # person | robot | nominal
    region: str  # '' for a profile that touched nothing
    trials: int  # of the profile
    contact: int  # trials with a true contact > 0.5 N on this region
    detected: int  # of those, the ones the sim held
    force: tuple[float, float, float]  # N, p50 / p99 / max of the region's peak over those trials
    target_n: float  # N (nan for a row without contact)
    over: int  # trials over the target
    first: int  # trials whose first contact was on this region
    robot_speed: tuple[float, float]  # m/s, p50 / max of the robot's own speed towards it at that first contact
    person_speed_max: float  # m/s, the fastest the person's point moved towards the robot there (robot-caused: ~0)
    v_pfl_min: float  # m/s, the smallest PFL speed for 25 N over those first contacts
    speed_judged: int  # first contacts whose robot speed is judged (person-caused, outside the head)
    speed_over: int  # of those, faster than their v_pfl
    latency: tuple[float, float, float]  # ms, p50 / p99 / max, first true contact to the sim's hold
    trips: int  # trials of the profile the sim held (for nominal: every one is false)
    false_trips: int  # held with no contact in a profile with no threat (nominal, head_turn)
    sim_hours: float  # h of the profile's sim time

    @property
    def false_per_hour(self) -> float:
        return self.false_trips / self.sim_hours if self.sim_hours else math.nan

    @property
    def met(self) -> bool:
        if self.who == Mover.NOMINAL.value:
            return self.trips == 0
        return self.over == 0 and self.speed_over == 0


def target_rows(results: list[TrialResult]) -> list[TargetRow]:
    """Per profile (person-caused first, then robot-caused, then nominal) and touched region: the issue's figures."""
    rows = []
    order = sorted(PROFILES, key=lambda p: (list(Mover).index(WHO_MOVES[p]), PROFILES.index(p)))
    for p in order:
        rs = [r for r in results if r.profile == p]
        if not rs:
            continue
        who = WHO_MOVES[p]
        common = {
            "profile": p,
            "who": who.value,
            "trials": len(rs),
            "trips": sum(r.tripped for r in rs),
            "false_trips": sum(r.false_trip for r in rs),
            "sim_hours": sum(r.sim_time for r in rs) / 3600,
        }
        regions = sorted({k for r in rs for k in r.regions})
        if not regions:
            nan2, nan3 = (math.nan,) * 2, (math.nan,) * 3
            rows.append(
                TargetRow(
                    region="",
                    contact=0,
                    detected=0,
                    force=nan3,
                    target_n=math.nan,
                    over=0,
                    first=0,
                    robot_speed=nan2,
                    person_speed_max=math.nan,
                    v_pfl_min=math.nan,
                    speed_judged=0,
                    speed_over=0,
                    latency=nan3,
                    **common,  # type: ignore[arg-type]
                )
            )
            continue
        for region in regions:
            touched = [r for r in rs if region in r.regions]
            verdicts = [
                next(
                    v
                    for v in judge(
                        p,
                        r.regions,
                        first_region=r.first_region,
                        robot_speed=r.robot_speed,
                        v_pfl=r.v_pfl,
                    )
                    if v.region == region
                )
                for r in touched
            ]
            firsts = [r for r in touched if r.first_region == region]
            judged = [v for v in verdicts if not math.isnan(v.speed_ratio)]
            forces = [r.regions[region] for r in touched]
            speeds = [r.robot_speed for r in firsts if not math.isnan(r.robot_speed)]
            lat = [r.latency_ms for r in touched if not math.isnan(r.latency_ms)]
            rows.append(
                TargetRow(
                    region=region,
                    contact=len(touched),
                    detected=sum(r.tripped for r in touched),
                    force=(_pct(forces, 50), _pct(forces, 99), max(forces)),
                    target_n=force_target(region, who),
                    over=sum(not v.force_met for v in verdicts),
                    first=len(firsts),
                    robot_speed=(_pct(speeds, 50), max(speeds, default=math.nan)),
                    person_speed_max=max(
                        (r.person_speed for r in firsts if not math.isnan(r.person_speed)), default=math.nan
                    ),
                    v_pfl_min=min((r.v_pfl for r in firsts if not math.isnan(r.v_pfl)), default=math.nan),
                    speed_judged=len(judged),
                    speed_over=sum(not v.speed_met for v in judged),
                    latency=(_pct(lat, 50), _pct(lat, 99), max(lat, default=math.nan)),
                    **common,  # type: ignore[arg-type]
                )
            )
    return rows


def _target(row: TargetRow) -> str:
    if row.who == Mover.NOMINAL.value:
        return "0 trips"
    if not row.region:
        return "no contact"
    speed = f"; robot ≤ v_pfl at 1st contact ({row.speed_over} over)" if row.speed_judged else ""
    return f"≤ {row.target_n:.0f} N ({row.over} over){speed}"


def _verdict(row: TargetRow) -> str:
    if row.met:
        return "met"
    if row.who == Mover.NOMINAL.value:
        return f"**missed** ({row.trips} trips)"
    return f"**missed** ({max(row.over, row.speed_over)} of {row.contact})"


def target_markdown(results: list[TrialResult]) -> str:
    """One row per profile and touched region, against the region's target by who moves."""
    lines = [
        "| profile | who moves | region | trials | contact | detected | true N p50 / p99 / max | target | "
        "robot m/s at 1st contact p50 / max (v_pfl min) | person m/s there max | latency ms p50 / p99 / max | "
        "false trips /h | |",
        "|---|---|---|---:|---:|---:|---|---|---|---:|---|---|---|",
    ]
    seen: set[str] = set()
    for r in target_rows(results):
        f50, f99, fmax = r.force
        l50, l99, lmax = r.latency
        s50, smax = r.robot_speed
        speed = "–" if not r.first else f"{_f(s50, '.3f')} / {_f(smax, '.3f')} ({_f(r.v_pfl_min, '.3f')})"
        false = "–"
        if r.profile not in THREATS and r.profile not in seen:
            false = f"{r.false_trips} ({_f(r.false_per_hour)}/h over {r.sim_hours * 60:.1f} min)"
        seen.add(r.profile)
        lines.append(
            f"| {r.profile} | {r.who} | {r.region or '–'} | {r.trials} | {r.contact} | "
            f"{f'{r.detected}/{r.contact}' if r.contact else '–'} | "
            f"{_f(f50)} / {_f(f99)} / {_f(fmax)} | {_target(r)} | {speed} | {_f(r.person_speed_max, '.2f')} | "
            f"{_f(l50, '.0f')} / {_f(l99, '.0f')} / {_f(lmax, '.0f')} | {false} | {_verdict(r)} |"
        )
    return "\n".join(lines)


def cpu_per_trial(results: list[TrialResult]) -> dict[str, tuple[float, float]]:
    """Per profile: mean and max CPU seconds of one trial (its process's time.process_time)."""
    out = {}
    for p in PROFILES:
        xs = [r.cpu_s for r in results if r.profile == p and not math.isnan(r.cpu_s)]
        if xs:
            out[p] = (float(np.mean(xs)), max(xs))
    return out
