"""Tools beside the services, for tests and benchmarks: never imported by a service.

``offline``: plan and execute a cycle in one process (the planner's core, the IK service's solver, the
sim's world and executor); ``local_ik``: the IK service's solver as an in-process IK client; ``measure``:
segment figures from recorded joint states and trajectories.
"""
