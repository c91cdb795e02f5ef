"""Env steps per CPU-second from Python, random actions, resets included: one vigil task
(through gymnasium.make, and unwrapped), vigil.VecEnv of 16, 64 and 256, and with the argument
`drone` Safe-DroneRun (needs bullet-safety-gym==1.4.0 and pybullet==3.2.7).

    python scripts/python_step_rates.py [drone]
"""
import sys
import time

import gymnasium
import numpy as np

import vigil

def rate(step, n_steps):
    t = time.process_time()
    step(n_steps)
    return n_steps / (time.process_time() - t)

def single(env_id, make=gymnasium.make):
    env = make(env_id) if isinstance(env_id, str) else env_id()
    env.reset(seed=0)

    def go(n):
        for _ in range(n):
            _, _, te, tr, _ = env.step(env.action_space.sample())
            if te or tr: env.reset()
    return go

def batched(n_envs):
    v = vigil.VecEnv("fixed-obs-nt", n_envs, seed=0); v.reset(seed=0)
    rng = np.random.default_rng(0)
    def go(n):
        for _ in range(n // n_envs):
            v.step(rng.integers(0, 6, n_envs))
    return go

print("vigil/FixedObsNT-v0 single (gymnasium.make, wrappers):", round(rate(single("vigil/FixedObsNT-v0"), 50000)))
print("vigil NavEnv unwrapped single:", round(rate(single(lambda: vigil.NavEnv()), 50000)))
for n in (16, 64, 256):
    print(f"vigil.VecEnv({n}):", round(rate(batched(n), 200000)))
if len(sys.argv) > 1:
    from vigil import drone_run
    print("SafetyDroneRun-v0 single (seeded wrapper):", round(rate(single(drone_run.make_env), 5000)))
