"""The simulator seam: `env.Env` and the generic step/branch types, a registry of simulator
families by suite (`registry.simulator_for`), and the adapters (Meta-World, robosuite) with
their exact snapshots, outcome labels and suites.

This package imports nothing heavy on its own, so that `mujoco`/`metaworld` stay optional;
`sim/` imports nothing above `embodiment/` and `shield/`. Importing it picks MuJoCo's rendering
backend for the platform (`rendering.py`) unless `MUJOCO_GL` is set, before any adapter imports
`mujoco`.
"""

from jepa_shield.sim.rendering import configure_rendering

configure_rendering()
