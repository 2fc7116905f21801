# Beside compose.yaml on an engine that may not raise a container's rlimits above the host's: a host without
# CAP_SYS_RESOURCE whose hard RLIMIT_NICE and RLIMIT_RTPRIO are 0, as on CI's machine kind (rootful podman inside
# a container). There `ulimits: nice: 25, rtprio: 20` fail with "error setting rlimits ... operation not
# permitted", and any ulimits given make podman set nofile to 1048576, above the host's limit, which fails alike.
#   podman-compose -f docker/compose.yaml -f docker/compose.no-sys-resource.yaml up
# The router, sim and safety monitor then run at normal priority: each logs a warning that it could take neither
# SCHED_FIFO nor nice -5 (docs/deployment.md). tests/integration/test_compose_up.py adds this file where needed.
services:
  zenoh:
    ulimits: !override { nofile: 1024, nproc: 1024 }
  sim:
    ulimits: !override { nofile: 1024, nproc: 1024 }
  safety:
    ulimits: !override { nofile: 1024, nproc: 1024 }
