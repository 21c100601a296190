"""The simulator seam: `env.Env` and the generic step/branch types, a registry of simulator
families by suite (`registry.simulator_for`), and the adapters (Meta-World, robosuite) with
their exact snapshots, outcome labels and suites.

This package imports nothing heavy on its own, so that `mujoco`/`metaworld` stay optional;
`sim/` imports nothing above `embodiment/` and `shield/`.
"""
