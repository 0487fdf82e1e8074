"""From the flight controller's command ``U = [U1, tau_phi, tau_theta, tau_psi]`` to the
rotors: the mixer (rotor thrusts) and the PWM chain (duty cycles) of the vehicle.

The vehicle's PWM map ``T_m`` (``vehicle.pwm_map``, paper (55)) gives the duty cycles
``PWM = T_m U`` at the battery voltage ``vehicle.pwm_map_voltage``, and a rotor gives
``F1 = 1 / (4 T_m[0,0])`` newtons per unit of duty cycle there (:mod:`firmware_sim.world.plant`), so
the rotor thrusts asked for are ``f = F1 T_m U`` (:func:`mix`). Motor order M1 rear-right, M2
front-right, M3 rear-left, M4 front-left.
"""

from __future__ import annotations

import numpy as np

from mpcgen.config.types import SimSettings, Vehicle

PWM_MAX = 1.0  # full duty cycle


def mix(U, vehicle: Vehicle) -> np.ndarray:
    """The rotor thrusts (4,) (N) that ``U`` asks for: ``F1 T_m U``, not clipped (a rotor
    gives 0 to ``vehicle.thrust_max``: clip where the simulator's rotors saturate)."""
    T_m = np.array(vehicle.pwm_map, dtype=float)
    return T_m @ np.asarray(U, float) / (4.0 * T_m[0, 0])


def pwm(U, vehicle: Vehicle, sim: SimSettings, voltage: float,
        pwm_max: float = PWM_MAX) -> np.ndarray:
    """The duty cycles (4,) in [0, ``pwm_max``] for ``U`` at the measured battery ``voltage``
    (V), with the battery compensation of ``sim.battery_compensation`` (:func:`actuator_chain`)."""
    return actuator_chain(np.array(vehicle.pwm_map, dtype=float), np.asarray(U, float), voltage,
                          vehicle.pwm_map_voltage, sim.battery_thrust_exponent,
                          sim.battery_compensation, pwm_max)


def actuator_chain(T_m: np.ndarray, U: np.ndarray, voltage: float, v_nom: float,
                   exponent: float, compensate: bool, pwm_max: float = PWM_MAX) -> np.ndarray:
    """PWM = T_m U (55), scaled by the battery compensation (paper step 5), clipped to
    [0, ``pwm_max``] (full duty cycle 1).

    The compensation inverts the plant's voltage law: ``PWM * (v_nom / V_measured)^exponent``.
    A motor's PWM is a duty cycle: each one is clipped to [0, 1] on its own (no desaturation
    mixing), so a saturated command loses torque and thrust as a real ESC would.

    Headroom: the plant is calibrated (:mod:`.plant`) so that PWM 1.0 gives ``F1 = 1 / (4
    T_m[0,0])`` = 5.11 N per rotor at ``v_nom = vehicle.pwm_map_voltage`` = 12.9 V, i.e.
    ``thrust_max`` (8.5 N) at full charge: hover takes PWM ~0.45, and Quanser's stock torque
    limits [1.09, 0.90, 0.098] N m, each exactly +-0.50 PWM through T_m (1.09 x 0.4581,
    0.90 x 0.5566, 0.098 x 5.1335), fit in [0, 1] around it. (Calibrated at 16.6 V instead,
    hover would take PWM 0.77 and leave a thrust-to-weight of only ~1.3.)
    """
    out = T_m @ U
    if compensate and voltage > 0:
        out = out * (v_nom / voltage) ** exponent
    return np.clip(out, 0.0, pwm_max)
