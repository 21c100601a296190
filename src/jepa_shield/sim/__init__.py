"""Simulation: Meta-World adapter with exact snapshots, outcome labels, task suites.

Import the submodules (`jepa_shield.sim.metaworld_env`, `.labels`, `.suite`); this package
imports nothing heavy on its own so that `mujoco`/`metaworld` stay optional.
"""
