#!/usr/bin/env python3
"""Geometric tracking control on SE(3) (Lee, Leok and McClamroch, "Geometric tracking control
of a quadrotor UAV on SE(3)", CDC 2010), as a quadsim controller process, in two forms:

    quadsim run --controller "python3 python/examples/se3_controller.py"                 # per vehicle
    quadsim run --vehicles 100 --controller "python3 python/examples/se3_controller.py --fleet-form vectorised"

Position loop: the desired force from the position and velocity errors and the reference's
acceleration, f = F_d . R e3. Attitude: R_d from the direction of F_d and the reference's yaw,
its angular velocity Omega_d from the reference's jerk (the time derivative of F_d's direction),
the attitude error on SO(3), e_R = vee(R_d^T R - R^T R_d) / 2, e_Omega = Omega - R^T R_d Omega_d,
and the moments M = -k_R e_R - k_Omega e_Omega + Omega x J Omega - J (Omega^ R^T R_d Omega_d).
(The angular-acceleration feedforward Omega_d_dot is left out: the slalom's is small.)

Then quadsim's command: the plant takes u of eq. (3), whose torques are
tau = (l u3, l u2, u4) (errata E6), so u = (f, M_2 / l, M_1 / l, M_3). The state carries ZYX
Euler angles (phi, theta, psi) and body rates; R = Rz(psi) Ry(theta) Rx(phi) as eq. (4) with
errata E3. Mass, inertia and arm length come from the scenario's [vehicle] (and its sweeps).

The gains are natural frequencies and damping ratios (scaled by the mass and the inertia):
position 4 rad/s, attitude 40 rad/s, both critically damped.

The law is written once, in :func:`se3_law`, on numbers that are either Python floats (one
vehicle: :class:`SE3`, a ``quadsim.Controller``, called once per vehicle per tick) or numpy
arrays over the fleet axis (:class:`SE3Fleet`, a ``quadsim.FleetController``, one call per
tick for the whole fleet, over numpy views of the received sample, writing into the loaned
command sample). Both forms run the same sequence of IEEE operations per vehicle; only cos,
sin and sqrt come from different libraries (Python's math, numpy's ufuncs), which may round
differently in the last bit. ``--fleet-form per-vehicle|vectorised`` (default per-vehicle)
picks the form; every other option is the runtime's (``--help``).
"""

import math
import os
import sys

import numpy as np

try:
    import quadsim
except ImportError:  # run from a checkout without the package installed
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
    import quadsim
from quadsim import contract

#: Position loop: natural frequency (rad/s) and damping ratio.
POSITION_WN, POSITION_ZETA = 4.0, 1.0
#: Attitude loop: natural frequency (rad/s) and damping ratio.
ATTITUDE_WN, ATTITUDE_ZETA = 40.0, 1.0


class Gains:
    """The law's constants from a vehicle's parameters. Given numpy arrays of the fleet's
    parameters (one entry per vehicle), every constant is such an array."""

    def __init__(self, m, g, l, jx, jy, jz):
        self.m, self.g, self.l = m, g, l
        self.jx, self.jy, self.jz = jx, jy, jz
        wp, zp = POSITION_WN, POSITION_ZETA
        wr, zr = ATTITUDE_WN, ATTITUDE_ZETA
        self.kx = m * wp * wp
        self.kv = m * 2.0 * zp * wp
        # Per axis: N m / rad and N m s / rad.
        self.kr = (jx * wr * wr, jy * wr * wr, jz * wr * wr)
        self.kw = (jx * 2.0 * zr * wr, jy * 2.0 * zr * wr, jz * 2.0 * zr * wr)
        self.mg = m * g
        self.f_floor = 1e-9 * m * g


def se3_law(k, x, v, euler, w, xr, vr, ar, jr, yaw, yaw_dot, cos, sin, sqrt, floor):
    """u = (u1, u2, u3, u4) of eq. (3) for the state (position x, velocity v, Euler angles,
    body rates w: 3 numbers each) and the reference (position, velocity, acceleration, jerk:
    3 each; yaw, yaw rate). Every number is a float, or a numpy array over the fleet axis;
    cos, sin, sqrt are math's or numpy's, floor(a, b) is max(a, b) (elementwise)."""
    m = k.m
    phi, theta, psi = euler
    # R = Rz(psi) Ry(theta) Rx(phi), eq. (4) (errata E3).
    cf, sf = cos(phi), sin(phi)
    ct, st = cos(theta), sin(theta)
    cp, sp = cos(psi), sin(psi)
    r00 = ct * cp
    r01 = sf * st * cp - cf * sp
    r02 = cf * st * cp + sf * sp
    r10 = ct * sp
    r11 = sf * st * sp + cf * cp
    r12 = cf * st * sp - sf * cp
    r20 = -st
    r21 = sf * ct
    r22 = cf * ct
    # Desired force: F = -k_x e_x - k_v e_v + m a_d + m g e3.
    kx, kv = k.kx, k.kv
    fx = (x[0] - xr[0]) * -kx - (v[0] - vr[0]) * kv + ar[0] * m
    fy = (x[1] - xr[1]) * -kx - (v[1] - vr[1]) * kv + ar[1] * m
    fz = (x[2] - xr[2]) * -kx - (v[2] - vr[2]) * kv + ar[2] * m + k.mg
    f = fx * r02 + fy * r12 + fz * r22  # F . R e3
    # Desired attitude: b3 along F (a free fall asked keeps the scale finite), b1 from the yaw.
    norm_f = floor(sqrt(fx * fx + fy * fy + fz * fz), k.f_floor)
    inv = 1.0 / norm_f
    b3x, b3y, b3z = fx * inv, fy * inv, fz * inv
    cy, sy = cos(yaw), sin(yaw)  # b1c = (cy, sy, 0)
    cdx, cdy = -yaw_dot * sy, yaw_dot * cy  # b1c_dot = (cdx, cdy, 0)
    # c = b3 x b1c, b2 = c / |c| (floored: b3 along b1c, a 90 degree tilt, leaves R_d's yaw undefined).
    cx, cyy, cz = -(b3z * sy), b3z * cy, b3x * sy - b3y * cy
    norm_c = floor(sqrt(cx * cx + cyy * cyy + cz * cz), 1e-9)
    inv = 1.0 / norm_c
    b2x, b2y, b2z = cx * inv, cyy * inv, cz * inv
    # b1 = b2 x b3.
    b1x = b2y * b3z - b2z * b3y
    b1y = b2z * b3x - b2x * b3z
    b1z = b2x * b3y - b2y * b3x
    # Omega_d from the feedforward: d/dt F ~ m j_d, so b3_dot = (I - b3 b3^T) m j_d / |F|.
    s = m / norm_f
    gx, gy, gz = jr[0] * s, jr[1] * s, jr[2] * s
    proj = gx * b3x + gy * b3y + gz * b3z
    dx, dy, dz = gx - b3x * proj, gy - b3y * proj, gz - b3z * proj
    # c_dot = b3_dot x b1c + b3 x b1c_dot; Omega_d3 = -(c_dot . b1) / |c|.
    ccx = -(dz * sy) + -(b3z * cdy)
    ccy = dz * cy + b3z * cdx
    ccz = (dx * sy - dy * cy) + (b3x * cdy - b3y * cdx)
    wd0 = -(dx * b2x + dy * b2y + dz * b2z)
    wd1 = dx * b1x + dy * b1y + dz * b1z
    wd2 = -(ccx * b1x + ccy * b1y + ccz * b1z) / norm_c
    # Errors on SO(3): E = R_d^T R (E_ij = b_i . R e_j), e_R = vee(E - E^T) / 2.
    er0 = 0.5 * ((b3x * r01 + b3y * r11 + b3z * r21) - (b2x * r02 + b2y * r12 + b2z * r22))
    er1 = 0.5 * ((b1x * r02 + b1y * r12 + b1z * r22) - (b3x * r00 + b3y * r10 + b3z * r20))
    er2 = 0.5 * ((b2x * r00 + b2y * r10 + b2z * r20) - (b1x * r01 + b1y * r11 + b1z * r21))
    # q = R^T R_d Omega_d ((R^T R_d)_ij = R e_i . b_j).
    a00 = r00 * b1x + r10 * b1y + r20 * b1z
    a01 = r00 * b2x + r10 * b2y + r20 * b2z
    a02 = r00 * b3x + r10 * b3y + r20 * b3z
    a10 = r01 * b1x + r11 * b1y + r21 * b1z
    a11 = r01 * b2x + r11 * b2y + r21 * b2z
    a12 = r01 * b3x + r11 * b3y + r21 * b3z
    a20 = r02 * b1x + r12 * b1y + r22 * b1z
    a21 = r02 * b2x + r12 * b2y + r22 * b2z
    a22 = r02 * b3x + r12 * b3y + r22 * b3z
    q0 = a00 * wd0 + a01 * wd1 + a02 * wd2
    q1 = a10 * wd0 + a11 * wd1 + a12 * wd2
    q2 = a20 * wd0 + a21 * wd1 + a22 * wd2
    w0, w1, w2 = w
    ew0, ew1, ew2 = w0 - q0, w1 - q1, w2 - q2
    # M = -k_R e_R - k_W e_W + W x J W - J (W x q).
    jx, jy, jz = k.jx, k.jy, k.jz
    jw0, jw1, jw2 = jx * w0, jy * w1, jz * w2
    kr, kw = k.kr, k.kw
    m0 = -(kr[0] * er0) - kw[0] * ew0 + (w1 * jw2 - w2 * jw1) - (w1 * q2 - w2 * q1) * jx
    m1 = -(kr[1] * er1) - kw[1] * ew1 + (w2 * jw0 - w0 * jw2) - (w2 * q0 - w0 * q2) * jy
    m2 = -(kr[2] * er2) - kw[2] * ew2 + (w0 * jw1 - w1 * jw0) - (w0 * q1 - w1 * q0) * jz
    # quadsim's inputs of eq. (3): tau = (l u3, l u2, u4).
    return f, m1 / k.l, m0 / k.l, m2


def rotor_forces(u1, u2, u3, u4, c):
    """The rotor forces the mixer's inverse asks for (the plant clips them; only flagged)."""
    q, yaw_f = u1 / 4.0, u4 / (4.0 * c)
    return q - u2 / 2 + yaw_f, q + u3 / 2 - yaw_f, q + u2 / 2 + yaw_f, q - u3 / 2 - yaw_f


class SE3(quadsim.Controller):
    """Lee et al.'s geometric controller for one vehicle, on Python floats."""

    def __init__(self, vehicle, scenario):
        super().__init__(vehicle, scenario)
        self.k = Gains(vehicle.mass, vehicle.gravity, vehicle.arm_length, *vehicle.inertia)
        self.c = vehicle.yaw_moment_ratio
        self.lo, self.hi = vehicle.rotor_force_min, vehicle.rotor_force_max

    def compute(self, state, ref):
        yaw, yaw_dot, _ = ref.psi.tolist()
        u = se3_law(self.k, state.position.tolist(), state.velocity.tolist(), state.euler.tolist(),
                    state.body_rates.tolist(), ref.position.tolist(), ref.velocity.tolist(),
                    ref.acceleration.tolist(), ref.jerk.tolist(), yaw, yaw_dot,
                    math.cos, math.sin, math.sqrt, max)
        sat = 0
        lo, hi = self.lo, self.hi
        if lo is not None or hi is not None:
            forces = rotor_forces(*u, self.c)
            if (lo is not None and min(forces) < lo) or (hi is not None and max(forces) > hi):
                sat = contract.SATURATION_ROTOR_LIMIT
        return u, sat


class SE3Fleet(quadsim.FleetController):
    """The same law for the whole fleet in one call: numpy over the fleet axis."""

    def __init__(self, vehicles, scenario):
        super().__init__(vehicles, scenario)
        col = lambda f: np.array([f(v) for v in vehicles], dtype=np.float64)
        self.k = Gains(col(lambda v: v.mass), col(lambda v: v.gravity), col(lambda v: v.arm_length),
                       col(lambda v: v.jx), col(lambda v: v.jy), col(lambda v: v.jz))
        self.c = col(lambda v: v.yaw_moment_ratio)
        self.lo, self.hi = vehicles[0].rotor_force_min, vehicles[0].rotor_force_max

    def compute_fleet(self, states, ref, out):
        # (3, N) views of the (N, 3) fields (no copy): x[0] is every vehicle's x.
        u = se3_law(self.k, states.position.T, states.velocity.T, states.euler.T, states.body_rates.T,
                    ref.position.T, ref.velocity.T, ref.acceleration.T, ref.jerk.T,
                    ref.psi[:, 0], ref.psi[:, 1], np.cos, np.sin, np.sqrt, np.maximum)
        cmd = out.u  # (N, 4): the loaned command sample itself
        for j in range(4):
            cmd[:, j] = u[j]
        lo, hi = self.lo, self.hi
        if lo is not None or hi is not None:
            forces = np.stack(rotor_forces(*u, self.c))
            over = np.zeros(len(self.c), dtype=bool)
            if lo is not None:
                over |= forces.min(axis=0) < lo
            if hi is not None:
                over |= forces.max(axis=0) > hi
            out.saturation[over] = contract.SATURATION_ROTOR_LIMIT


FORMS = {"per-vehicle": SE3, "vectorised": SE3Fleet}


def main(argv=None):
    """The runtime's options, and --fleet-form (taken out before the runtime parses the rest)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    form = "per-vehicle"
    for i, a in enumerate(argv):
        if a == "--fleet-form" or a.startswith("--fleet-form="):
            value = a.split("=", 1)[1] if "=" in a else (argv[i + 1] if i + 1 < len(argv) else "")
            del argv[i:i + (1 if "=" in a else 2)]
            if value not in FORMS:
                print(f"se3_controller.py: error: argument --fleet-form: {value!r} is not a form: use "
                      f"{' or '.join(FORMS)}", file=sys.stderr)
                sys.exit(2)
            form = value
            break
    quadsim.main(FORMS[form], argv, prog="se3_controller.py")


if __name__ == "__main__":
    main()
