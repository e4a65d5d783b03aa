"""Your own controller on the ground truth: leg-space PD with gravity compensation at the
measured pose (Takegaki & Arimoto 1981), written as a law of ``rps3_mj.control.law``.

    python docs/examples/pd_gravity.py [--plant mujoco] [--duration 0.3]
"""

import argparse

import numpy as np

from rps3_mj.control.law import CompiledLaw, gravity_forces, leg_jacobian, leg_lengths
from rps3_mj.sim.loop import simulate
from rps3_mj.studies import scenarios


def pd_gravity(meas, ref, gains, model, mem, out):
    """F = G(x) + Kp (l_r - l) + Kd (l_r' - S); gains [Kp (N/m), Kd (N s/m)]; no memory."""
    l_r, J = np.empty(3), np.empty((3, 3))
    leg_lengths(model, ref[0], l_r)  # the reference's leg lengths (inverse kinematics) ...
    leg_jacobian(model, ref[0], J)  # ... and rates l_r' = J_x(x_r) x_r'
    gravity_forces(model, meas[0], out[0])  # V~(q, 0) at the measured pose
    for i in range(3):
        S_r = J[i, 0] * ref[1, 0] + J[i, 1] * ref[1, 1] + J[i, 2] * ref[1, 2]
        out[0, i] += gains[0] * (l_r[i] - meas[2, i]) + gains[1] * (S_r - meas[3, i])


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--plant", choices=("analytic", "mujoco"), default="analytic")
    p.add_argument("--duration", type=float, default=0.3, help="simulated time (s)")
    a = p.parse_args(argv)
    sc = scenarios.get("nominal")
    # Kp = m omega^2, Kd = 2 m omega for one leg's ~32 kg at omega = 25 1/s
    ctrl = CompiledLaw(pd_gravity, sc.controller_params, [20000.0, 1600.0], name="pd_gravity")
    res = simulate(
        ctrl,
        sc.reference,
        x0=sc.x0,
        duration=a.duration,
        plant=a.plant,
        plant_params=sc.plant_params,
        dt=sc.dt,
        control_dt=sc.control_dt,
    )
    e = np.abs(res.x - res.x_ref)
    print(
        f"pd_gravity on the {a.plant} plant: max |e| (mrad, mrad, mm) {e[0] * 1e3} at t = 0, "
        f"{e[-1] * 1e3} at t = {res.t[-1]:g} s"
    )


if __name__ == "__main__":
    main()
