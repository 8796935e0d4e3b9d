#!/usr/bin/env python3
"""Geometric tracking control on SE(3) (Lee, Leok and McClamroch, "Geometric tracking control
of a quadrotor UAV on SE(3)", CDC 2010), as a quadsim controller process:

    ./launch.sh --controller "python3 python/examples/se3_controller.py"

Position loop: the desired force from the position and velocity errors and the reference's
acceleration, f = F_d . R e3. Attitude: R_d from the direction of F_d and the reference's yaw,
its angular velocity Omega_d from the reference's jerk (the time derivative of F_d's direction),
the attitude error on SO(3), e_R = vee(R_d^T R - R^T R_d) / 2, e_Omega = Omega - R^T R_d Omega_d,
and the moments M = -k_R e_R - k_Omega e_Omega + Omega x J Omega - J (Omega^ R^T R_d Omega_d).
(The angular-acceleration feedforward Omega_d_dot is left out: the slalom's is small.)

Then quadsim's command: the plant takes u of eq. (3), whose torques are
tau = (l u3, l u2, u4) (errata E6), so u = (f, M_2 / l, M_1 / l, M_3). The state carries ZYX
Euler angles (phi, theta, psi) and body rates; R = Rz(psi) Ry(theta) Rx(phi) as eq. (4) with
errata E3. Mass, inertia and arm length come from the scenario's [vehicle].

The gains are natural frequencies and damping ratios (scaled by the mass and the inertia):
position 4 rad/s, attitude 40 rad/s, both critically damped. The hot path allocates no numpy
array: every vector, matrix and view is made once and written in place (what remains are
numpy scalars and Python floats, about 1 KiB of short-lived objects a call; 26 us a call on the
test machine).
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


def _cross(a, b, out):
    """out = a x b for 3-vectors (no allocation)."""
    a0, a1, a2 = a[0], a[1], a[2]
    b0, b1, b2 = b[0], b[1], b[2]
    out[0] = a1 * b2 - a2 * b1
    out[1] = a2 * b0 - a0 * b2
    out[2] = a0 * b1 - a1 * b0
    return out


class SE3(quadsim.Controller):
    """Lee et al.'s geometric controller for one vehicle."""

    #: Position loop: natural frequency (rad/s) and damping ratio.
    POSITION_WN, POSITION_ZETA = 4.0, 1.0
    #: Attitude loop: natural frequency (rad/s) and damping ratio.
    ATTITUDE_WN, ATTITUDE_ZETA = 40.0, 1.0

    def __init__(self, vehicle, scenario):
        super().__init__(vehicle, scenario)
        self.m = vehicle.mass
        self.g = vehicle.gravity
        self.l = vehicle.arm_length
        self.c = vehicle.yaw_moment_ratio
        self.J = np.array(vehicle.inertia)
        wp, zp = self.POSITION_WN, self.POSITION_ZETA
        wr, zr = self.ATTITUDE_WN, self.ATTITUDE_ZETA
        self.kx = self.m * wp * wp
        self.kv = self.m * 2.0 * zp * wp
        self.kR = self.J * wr * wr  # per axis, N m / rad
        self.kW = self.J * 2.0 * zr * wr  # per axis, N m s / rad
        self.limits = (vehicle.rotor_force_min, vehicle.rotor_force_max)
        z = lambda *shape: np.zeros(shape)
        self.R, self.Rd, self.E = z(3, 3), z(3, 3), z(3, 3)
        self.RtRd = z(3, 3)
        self.F, self.Fdot = z(3), z(3)
        self.b1c, self.b1c_dot = z(3), z(3)
        self.b2, self.cvec, self.cdot, self.tmp = z(3), z(3), z(3), z(3)
        self.b3dot = z(3)
        self.Wd, self.Wd_body, self.eR, self.eW = z(3), z(3), z(3), z(3)
        self.JW, self.M = z(3), z(3)
        self.u = z(4)
        # Views made once (a view is an object too): the columns of R_d, the transposes.
        self.b1, self.b2, self.b3 = self.Rd[:, 0], self.Rd[:, 1], self.Rd[:, 2]
        self.RdT, self.RT = self.Rd.T, self.R.T

    def compute(self, state, ref):
        m, g = self.m, self.g
        R, Rd, F, Fdot = self.R, self.Rd, self.F, self.Fdot
        # R = Rz(psi) Ry(theta) Rx(phi), eq. (4) (errata E3).
        phi, theta, psi = state.euler[0], state.euler[1], state.euler[2]
        cf, sf = math.cos(phi), math.sin(phi)
        ct, st = math.cos(theta), math.sin(theta)
        cp, sp = math.cos(psi), math.sin(psi)
        R[0, 0] = ct * cp
        R[0, 1] = sf * st * cp - cf * sp
        R[0, 2] = cf * st * cp + sf * sp
        R[1, 0] = ct * sp
        R[1, 1] = sf * st * sp + cf * cp
        R[1, 2] = cf * st * sp - sf * cp
        R[2, 0] = -st
        R[2, 1] = sf * ct
        R[2, 2] = cf * ct
        # Desired force: F = -k_x e_x - k_v e_v + m g e3 + m a_d.
        np.subtract(state.position, ref.position, out=self.tmp)
        np.multiply(self.tmp, -self.kx, out=F)
        np.subtract(state.velocity, ref.velocity, out=self.tmp)
        self.tmp *= self.kv
        F -= self.tmp
        np.multiply(ref.acceleration, m, out=self.tmp)
        F += self.tmp
        F[2] += m * g
        f = F[0] * R[0, 2] + F[1] * R[1, 2] + F[2] * R[2, 2]  # F . R e3
        # Desired attitude: b3 along F, b1 from the reference's yaw.
        norm_F = math.sqrt(F[0] * F[0] + F[1] * F[1] + F[2] * F[2])
        if norm_F < 1e-9 * m * g:
            norm_F = 1e-9 * m * g  # free fall asked: keep the last direction's scale finite
        b3 = self.b3
        np.multiply(F, 1.0 / norm_F, out=b3)
        yaw, yaw_dot = ref.psi[0], ref.psi[1]
        b1c, b1c_dot = self.b1c, self.b1c_dot
        b1c[0], b1c[1] = math.cos(yaw), math.sin(yaw)
        b1c_dot[0], b1c_dot[1] = -yaw_dot * b1c[1], yaw_dot * b1c[0]
        cvec = _cross(b3, b1c, self.cvec)
        norm_c = math.sqrt(cvec[0] * cvec[0] + cvec[1] * cvec[1] + cvec[2] * cvec[2])
        if norm_c < 1e-9:
            norm_c = 1e-9  # b3 along b1c (a 90 degree tilt): R_d's yaw is undefined there
        b2 = self.b2
        np.multiply(cvec, 1.0 / norm_c, out=b2)
        b1 = self.b1
        _cross(b2, b3, b1)
        # Omega_d from the feedforward: d/dt F ~ m j_d, so b3_dot = (I - b3 b3^T) m j_d / |F|.
        np.multiply(ref.jerk, m / norm_F, out=Fdot)
        b3dot = self.b3dot
        proj = Fdot[0] * b3[0] + Fdot[1] * b3[1] + Fdot[2] * b3[2]
        np.multiply(b3, proj, out=self.tmp)
        np.subtract(Fdot, self.tmp, out=b3dot)
        # c = b3 x b1c: c_dot = b3_dot x b1c + b3 x b1c_dot; Omega_d3 = -(c_dot . b1) / |c|.
        _cross(b3dot, b1c, self.cdot)
        self.cdot += _cross(b3, b1c_dot, self.tmp)
        Wd = self.Wd
        Wd[0] = -(b3dot[0] * b2[0] + b3dot[1] * b2[1] + b3dot[2] * b2[2])
        Wd[1] = b3dot[0] * b1[0] + b3dot[1] * b1[1] + b3dot[2] * b1[2]
        Wd[2] = -(self.cdot[0] * b1[0] + self.cdot[1] * b1[1] + self.cdot[2] * b1[2]) / norm_c
        # Errors on SO(3).
        E = np.matmul(self.RdT, R, out=self.E)  # R_d^T R
        eR = self.eR
        eR[0] = 0.5 * (E[2, 1] - E[1, 2])
        eR[1] = 0.5 * (E[0, 2] - E[2, 0])
        eR[2] = 0.5 * (E[1, 0] - E[0, 1])
        RtRd = np.matmul(self.RT, Rd, out=self.RtRd)
        Wdb = np.matmul(RtRd, Wd, out=self.Wd_body)  # R^T R_d Omega_d
        W = state.body_rates
        np.subtract(W, Wdb, out=self.eW)
        # M = -k_R e_R - k_W e_W + W x J W - J (W^ R^T R_d Omega_d).
        M = self.M
        np.multiply(self.kR, eR, out=M)
        np.negative(M, out=M)
        np.multiply(self.kW, self.eW, out=self.tmp)
        M -= self.tmp
        np.multiply(self.J, W, out=self.JW)
        M += _cross(W, self.JW, self.tmp)
        _cross(W, Wdb, self.tmp)
        self.tmp *= self.J
        M -= self.tmp
        # quadsim's inputs of eq. (3): tau = (l u3, l u2, u4).
        u = self.u
        u[0] = f
        u[1] = M[1] / self.l
        u[2] = M[0] / self.l
        u[3] = M[2]
        sat = 0
        lo, hi = self.limits
        if lo is not None or hi is not None:
            # Rotor forces the mixer's inverse asks for (the plant clips them; only flagged).
            q, yaw_f = u[0] / 4.0, u[3] / (4.0 * self.c)
            forces = (q - u[1] / 2 + yaw_f, q + u[2] / 2 - yaw_f, q + u[1] / 2 + yaw_f, q - u[2] / 2 - yaw_f)
            if (lo is not None and min(forces) < lo) or (hi is not None and max(forces) > hi):
                sat = contract.SATURATION_ROTOR_LIMIT
        return u, sat


if __name__ == "__main__":
    quadsim.main(SE3, prog="se3_controller.py")
