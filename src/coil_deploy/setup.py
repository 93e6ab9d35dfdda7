"""ament_python package coil_deploy; also installable with pip (console scripts)."""

import os
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'coil_deploy'
HERE = os.path.dirname(os.path.abspath(__file__))
# The scenario files live at the repository root (config/); a source checkout or colcon
# build installs them to share/coil_deploy/config. A copy of them inside the package
# (share dir) is what `ros2 run ... --params-file $(ros2 pkg prefix ...)` users find.
CONFIG = sorted(glob(os.path.join(HERE, '..', '..', 'config', '*.yaml')))
OVERLAYS = sorted(glob(os.path.join(HERE, '..', '..', 'config', 'overlays', '*.yaml')))
LAUNCH = sorted(glob(os.path.join(HERE, 'launch', '*.launch.py')))

NODES = ['plant_simulator', 'joint_controller', 'base_controller', 'growth_estimator',
         'safety_supervisor', 'operator_console', 'recorder']

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={'coil_deploy.core.plant': ['plant_kernel.c'],
                  'coil_deploy.core.loop': ['tick_kernel.c', 'tick_state.h', 'pyfloat.h'],
                  'coil_deploy.ros': ['fastdds_profiles.xml',
                                      'fastdds_profiles_localhost.xml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', [os.path.relpath(p, HERE) for p in CONFIG]),
        ('share/' + PACKAGE + '/config/overlays', [os.path.relpath(p, HERE) for p in OVERLAYS]),
        ('share/' + PACKAGE + '/launch', [os.path.relpath(p, HERE) for p in LAUNCH]),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='coil_deploy maintainers',
    maintainer_email='maintainers@coil-deploy.invalid',
    description='Simulation and force control of robotic endovascular coil deployment '
                '(van der Staaij, TU Delft 2022) as a ROS 2 node graph.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [f'{n} = {PACKAGE}.ros.nodes.{n}:main' for n in NODES] + [
            'coil_deploy_simulate = coil_deploy.app.simulate:main',
            'coil_deploy_report = coil_deploy.analysis.figures:main',
            'start_plant = coil_deploy.app.start_plant:main',
            'container = coil_deploy.ros.container:main',
        ],
    },
)
