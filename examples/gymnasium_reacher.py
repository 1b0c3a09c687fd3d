"""Drive gymnasium's MuJoCo Reacher-v5 (a 2-joint arm at 50 Hz) with ANTSM, in gymnasium's own
loop: ``env.step`` integrates, tdcontrol only computes the torque with ``Controller.step``.

``M_bar`` comes from the arm's description (the model file gymnasium ships), through
``tdcontrol.studies.design``'s rule; the controller never reads the simulator. The shoulder is a
continuous joint (no limits), so its error and differences wrap to (-pi, pi].

Needs ``pip install 'tdcontrol[gym]'`` (gymnasium with MuJoCo; no download at run time).

    python examples/gymnasium_reacher.py [--controller tdc|antsm] [--seconds 10]
"""

from __future__ import annotations

import argparse

import numpy as np

import tdcontrol as tc
from tdcontrol.analysis import suggest_M_bar
from tdcontrol.studies.design import default_trajectory, saturation


def run(controller: str = "antsm", seconds: float = 10.0, seed: int = 0) -> dict:
    """Track slow sinusoids with ``controller`` on Reacher-v5 for ``seconds``; return the
    RMSE per joint [rad], the share of samples at the torque limit and the run's arrays."""
    import gymnasium as gym

    env = gym.make("Reacher-v5")
    env.reset(seed=seed)
    sim = env.unwrapped
    dt = sim.dt  # 2 engine steps of 10 ms per env.step: 50 Hz
    gear = sim.model.actuator_gear[:, 0].copy()  # torque = gear * action, action in [-1, 1]
    limit = gear * sim.model.actuator_ctrlrange[:, 1]

    # The controller's constant inertia estimate, from the description only.
    arm = tc.plants.MujocoPlant.from_file(sim.fullpath)
    traj = default_trajectory(arm)
    t = np.arange(round(seconds / dt) + 1) * dt
    q_d, dq_d, ddq_d = traj.sample(t)
    box = np.stack([q_d.min(axis=0) - 0.2, q_d.max(axis=0) + 0.2], axis=1)
    M_bar = suggest_M_bar(arm, n_samples=300, bounds=box).M_bar
    cls = {"tdc": tc.TDC, "antsm": tc.ANTSM}[controller]
    ctrl = cls(2, dt=dt, M_bar=M_bar, tau_max=limit, continuous_joints=[True, False])

    # Start on the reference, at rest.
    qpos, qvel = sim.data.qpos.copy(), np.zeros_like(sim.data.qvel)
    qpos[:2] = q_d[0]
    sim.set_state(qpos, qvel)
    q_log, tau_log = np.empty((len(t), 2)), np.empty((len(t), 2))
    ref = np.empty((3, 2))
    for k in range(len(t)):
        q = sim.data.qpos[:2].copy()  # the arm's encoders
        ref[0], ref[1], ref[2] = q_d[k], dq_d[k], ddq_d[k]
        tau = ctrl.step(t[k], q, None, ref)
        q_log[k], tau_log[k] = q, tau
        env.step((tau / gear).astype(np.float32))
    env.close()
    error = q_d - q_log
    result = tc.Result(t=t, q=q_log, dq=np.gradient(q_log, dt, axis=0), q_d=q_d, dq_d=dq_d,
                       error=error, tau=tau_log, h=np.full_like(q_log, np.nan),
                       h_hat=np.full_like(q_log, np.nan), K_hat=np.full_like(q_log, np.nan),
                       s=np.full_like(q_log, np.nan))
    frac, _ = saturation(result, limit)
    return {"rmse": np.sqrt(np.mean(error**2, axis=0)),
            "rmse_after_1s": np.sqrt(np.mean(error[t >= 1.0] ** 2, axis=0)),
            "saturation": frac, "M_bar": np.asarray(M_bar), "result": result}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controller", choices=("tdc", "antsm"), default="antsm")
    parser.add_argument("--seconds", type=float, default=10.0)
    args = parser.parse_args()
    out = run(args.controller, args.seconds)
    print(f"Reacher-v5 at 50 Hz, {args.controller}, M_bar = {np.round(out['M_bar'], 4)}")
    print(f"RMSE [deg]: {np.round(np.degrees(out['rmse']), 3)}, after 1 s: "
          f"{np.round(np.degrees(out['rmse_after_1s']), 3)}; at the torque limit in "
          f"{100 * out['saturation']:.1f} % of the samples")


if __name__ == "__main__":
    main()
