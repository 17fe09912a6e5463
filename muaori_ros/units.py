"""Unit conversions between the human edges (kPa, mL, mL/min, mm) and SI on topics (REP 103)."""
from __future__ import annotations

PA_PER_KPA = 1000.0
M3_PER_ML = 1e-6
M3_S_PER_ML_MIN = 1e-6 / 60.0
M_PER_MM = 1e-3
S_PER_MIN = 60.0
NS_PER_S = 1_000_000_000


def kpa_to_pa(value: float) -> float:
    return value * PA_PER_KPA


def pa_to_kpa(value: float) -> float:
    return value / PA_PER_KPA


def ml_to_m3(value: float) -> float:
    return value * M3_PER_ML


def m3_to_ml(value: float) -> float:
    return value / M3_PER_ML


def ml_min_to_m3_s(value: float) -> float:
    return value * M3_S_PER_ML_MIN


def m3_s_to_ml_min(value: float) -> float:
    return value / M3_S_PER_ML_MIN


def ml_min_to_ml_s(value):
    """mL/min -> mL/s (a float or a numpy array)."""
    return value / S_PER_MIN


def ml_s_to_ml_min(value):
    """mL/s -> mL/min (a float or a numpy array)."""
    return value * S_PER_MIN


def flow_ml_min(volume_change_ml, duration_s):
    """Mean flow (mL/min) of a volume change over a duration (floats or numpy arrays)."""
    return ml_s_to_ml_min(volume_change_ml / duration_s)


def mm_to_m(value: float) -> float:
    return value * M_PER_MM


def m_to_mm(value: float) -> float:
    return value / M_PER_MM


def seconds_to_ns(t_s: float) -> int:
    return int(round(t_s * NS_PER_S))


def ns_to_seconds(t_ns: int) -> float:
    return t_ns / NS_PER_S
