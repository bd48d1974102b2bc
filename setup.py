from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'dimopt_ros'
NODES = {
    'trajectory_node': 'dimopt_ros.nodes.trajectory_node:main',
    'dynamics_node': 'dimopt_ros.nodes.dynamics_node:main',
    'optimizer_node': 'dimopt_ros.nodes.optimizer_node:main',
    'replay': 'dimopt_ros.nodes.replay_node:main',
}

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['tests']),
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (f'share/{PACKAGE}/launch', glob('launch/*.launch.py')),
        (f'share/{PACKAGE}/config', glob('config/*.yaml') + glob('config/*.xml')
         + glob('config/*.rviz') + glob('config/*.json')),
    ],
    install_requires=['setuptools'],
    # colcon test runs pytest for a package that declares it here
    tests_require=['pytest'],
    extras_require={'test': ['pytest', 'hypothesis']},
    zip_safe=True,
    maintainer='dimopt_ros developers',
    maintainer_email='dimopt@example.org',
    description='Design-in-the-loop optimisation of 3R arm link lengths over ROS 2',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [f'{name} = {target}' for name, target in NODES.items()]
        + ['dimopt = dimopt_ros.cli:main'],
    },
)
