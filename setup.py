"""ament_python package setup: nodes install to lib/quad_fntsmc so `ros2 run` finds them."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'quad_fntsmc'

NODES = [
    'trajectory = quad_fntsmc.nodes.trajectory_node:main',
    'position_controller = quad_fntsmc.nodes.position_controller_node:main',
    'attitude_controller = quad_fntsmc.nodes.attitude_controller_node:main',
    'plant = quad_fntsmc.nodes.plant_node:main',
    # the nodes above in one process, on one executor (quad_fntsmc/nodes/composed.py)
    'composed = quad_fntsmc.nodes.composed:main',
]

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', glob('config/*.yaml') + glob('config/*.xml')),
        ('share/' + PACKAGE + '/launch', glob('launch/*.launch.py')),
    ],
    python_requires='>=3.10',
    # numerical core; rclpy and the message packages come from the ROS install or the `ros` extra
    install_requires=['setuptools', 'numpy>=1.24', 'scipy>=1.10', 'numba>=0.59', 'PyYAML>=6',
                      'matplotlib>=3.7', 'tqdm>=4.60'],
    extras_require={
        # PyPI builds of rclpy/Fast DDS/common_interfaces for machines without an apt ROS 2
        'ros': ['ros-jazzy-rclpy[fastrtps]', 'ros-jazzy-common-interfaces', 'rosbags>=0.10'],
        # the MAVLink backend; pyserial for serial-port URLs (/dev/ttyACM0,921600)
        'mavlink': ['pymavlink>=2.4', 'pyserial>=3.5'],
        'test': ['pytest>=7', 'colcon-common-extensions', 'hypothesis>=6'],
        # --cluster for montecarlo / tune / report: Dask distributed (docs/cluster.md)
        'cluster': ['dask>=2024.1', 'distributed>=2024.1'],
        # benchmarks/bench_rotorpy.py: our controllers on RotorPy's simulator
        'benchmark': ['rotorpy>=2'],
    },
    zip_safe=True,
    maintainer='quad_fntsmc maintainers',
    maintainer_email='maintainers@quad-fntsmc.invalid',
    description='FNTSMC + RBFNN quadrotor flight control stack for ROS 2',
    license='Apache-2.0',
    entry_points={
        'console_scripts': NODES + ['quad-fntsmc = quad_fntsmc.cli:main'],
    },
)
