# syntax=docker/dockerfile:1
# coil_deploy on the official ROS 2 Jazzy image (Ubuntu 24.04 Noble, Python 3.12).
# The build context is the repository root:
#   docker build -f docker/Dockerfile -t coil_deploy:jazzy .
#   mkdir -p runs && docker run --rm -v "$PWD/runs:/data" coil_deploy:jazzy
# Stages: base (ROS 2 + the Python dependencies), build (colcon build of src/ in /ws),
# runtime (base + /ws/install, the scenario files and the orchestration; no sources,
# no build/ or log/, runs as the non-root user coil). See docker/README.md.

# ---- base: ROS 2 Jazzy and the Python dependencies --------------------------------------
FROM ros:jazzy-ros-base-noble AS base

SHELL ["/bin/bash", "-o", "pipefail", "-c"]
ENV DEBIAN_FRONTEND=noninteractive \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PYTHONUNBUFFERED=1

# The scientific stack from Ubuntu: built for the system Python and the NumPy 1.26 that
# ROS 2 Jazzy's own Python packages are built against (the rosdep keys of package.xml:
# python3-numpy, python3-scipy, python3-shapely, python3-yaml, python3-matplotlib).
# build-essential (gcc) comes with ros-base: core/kernel.py compiles the optional plant
# kernel with it (done once below, at build time).
RUN apt-get update \
 && apt-get install -y --no-install-recommends \
        python3-numpy \
        python3-scipy \
        python3-shapely \
        python3-yaml \
        python3-matplotlib \
        python3-pip \
 && rm -rf /var/lib/apt/lists/*

# rosbags (no rosdep key) and trimesh (rosdep key python3-trimesh-pip, no apt package)
# from PyPI at the versions pinned in requirements.txt. Ubuntu 24.04 marks its Python
# externally managed (PEP 668), so pip needs --break-system-packages. That is safe here:
# as root pip writes to /usr/local/lib/python3.12/dist-packages, never into apt's
# /usr/lib/python3/dist-packages, and the constraints (docker/pip-constraints.txt plus
# the apt packages at their installed versions) forbid it to install another numpy,
# scipy, shapely, matplotlib or PyYAML: a dependency asking for NumPy 2 fails the build
# instead of shadowing Jazzy's NumPy 1.26. (A venv with --system-site-packages would do
# the same, but every ros2-run executable's #!/usr/bin/python3 would then miss it.)
COPY requirements.txt docker/pip-constraints.txt /tmp/coil_deploy/
RUN cd /tmp/coil_deploy \
 && python3 -m pip list --format=freeze \
      | grep -iE '^(numpy|scipy|shapely|matplotlib|pyyaml)==' >> pip-constraints.txt \
 && test "$(grep -ciE '^(numpy|scipy|shapely|matplotlib|pyyaml)==' pip-constraints.txt)" -eq 5 \
 && grep -E '^(rosbags|trimesh)==' requirements.txt > pip-requirements.txt \
 && test "$(wc -l < pip-requirements.txt)" -eq 2 \
 && python3 -m pip install --break-system-packages --root-user-action=ignore \
        -c pip-constraints.txt -r pip-requirements.txt \
 && python3 -c "import numpy, rosbags, trimesh; assert numpy.__version__.startswith('1.'), numpy.__version__" \
 && rm -rf /tmp/coil_deploy

# ---- build: colcon build of the package in the workspace /ws ------------------------------
FROM base AS build

WORKDIR /ws
# setup.py installs ../../config/*.yaml (the repository's config/) into share/coil_deploy.
COPY config /ws/config
COPY src/coil_deploy /ws/src/coil_deploy
# A malformed package.xml makes colcon build a plain Python package: refuse that.
RUN source /opt/ros/jazzy/setup.bash \
 && colcon list --base-paths src > /tmp/colcon_list.txt \
 && grep -q '(ros.ament_python)' /tmp/colcon_list.txt \
 && colcon build --base-paths src --event-handlers console_cohesion+ \
 && test -x install/coil_deploy/lib/coil_deploy/plant_simulator \
 && test -f install/coil_deploy/share/coil_deploy/launch/bringup.launch.py

# ---- runtime ------------------------------------------------------------------------------
FROM base AS runtime

LABEL org.opencontainers.image.title="coil_deploy" \
      org.opencontainers.image.description="Simulation and force control of robotic endovascular coil deployment as a ROS 2 Jazzy node graph" \
      org.opencontainers.image.licenses="Apache-2.0"

ARG USER_NAME=coil
ARG USER_UID=1000
ARG USER_GID=1000
# Ubuntu 24.04 images ship a user "ubuntu" with uid 1000: make room for ours.
RUN if id -u ubuntu >/dev/null 2>&1; then userdel --remove ubuntu; fi \
 && if getent group ubuntu >/dev/null; then groupdel ubuntu; fi \
 && groupadd --gid "${USER_GID}" "${USER_NAME}" \
 && useradd --uid "${USER_UID}" --gid "${USER_GID}" --create-home --shell /bin/bash \
        "${USER_NAME}" \
 && mkdir -p /data /opt/coil_deploy/cache/matplotlib \
 && chown "${USER_UID}:${USER_GID}" /data \
 && chmod 1777 /opt/coil_deploy/cache /opt/coil_deploy/cache/matplotlib

COPY --from=build /ws/install /ws/install
COPY config /ws/config
COPY launch_scripts /ws/launch_scripts
COPY docker/entrypoint.sh /ws/entrypoint.sh
RUN chmod 0755 /ws/entrypoint.sh

# Single container: DDS stays inside it (compose.yaml sets SUBNET for the multi-container
# graph). Caches in a fixed place any uid can read (docker run --user ...): the compiled
# plant kernel and matplotlib's font cache are made below, once; ROS logs go to /tmp.
ENV ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST \
    XDG_CACHE_HOME=/opt/coil_deploy/cache \
    MPLCONFIGDIR=/opt/coil_deploy/cache/matplotlib \
    MPLBACKEND=Agg \
    ROS_LOG_DIR=/tmp/ros_log \
    SCENARIO=r4a_deployment

USER ${USER_NAME}
WORKDIR /ws
# Smoke test of the image and the caches: the ament index finds the package, the plant
# kernel and the compiled control tick compile (else the run falls back to pure Python:
# correct, only slower; the tick's pyfloat.h covers this image's CPython 3.12), matplotlib
# builds its font cache, and a 0.2 s in-process run of the default scenario completes.
RUN /ws/entrypoint.sh bash -c ' \
        set -e; \
        test "$(ros2 pkg prefix coil_deploy)" = /ws/install/coil_deploy; \
        ros2 pkg executables coil_deploy | grep -q "coil_deploy start_plant"; \
        python3 -c "from coil_deploy.core.plant import kernel; assert kernel.load(), kernel.why_not"; \
        python3 -c "from coil_deploy.core.loop import compiled as c; assert c.load(), c.why_not"; \
        python3 -c "import matplotlib.pyplot"; \
        printf "/**:\n  ros__parameters:\n    scenario:\n      duration: 0.2\n" \
            > /tmp/smoke.yaml; \
        python3 -m coil_deploy.simulate --scenario "/ws/config/${SCENARIO}.yaml" \
            --scenario /tmp/smoke.yaml --out /tmp/smoke --no-report; \
        rm -rf /tmp/smoke /tmp/smoke.yaml /tmp/ros_log'

ENTRYPOINT ["/ws/entrypoint.sh"]
# The default deployment scenario through the node graph, into the mounted volume /data
# (a new directory per run: bringup.py refuses to overwrite a bag). -e SCENARIO=<name>
# picks another file of /ws/config.
CMD ["bash", "-c", "exec python3 /ws/launch_scripts/bringup.py --scenario \"/ws/config/${SCENARIO}.yaml\" --out \"/data/${SCENARIO}_$(date -u +%Y%m%dT%H%M%SZ)\""]
