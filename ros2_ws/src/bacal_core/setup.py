from setuptools import find_packages, setup

package_name = 'bacal_core'

# One file for two installers: colcon (ament_python, ROS 2 Jazzy) and plain pip into a venv
# without ROS, where the console commands are bacal-replay, bacal-report, bacal-design and
# bacal-info.
setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    python_requires='>=3.10',
    install_requires=['setuptools', 'numpy', 'scipy', 'filterpy', 'PyYAML', 'matplotlib', 'mcap',
                      'mcap-ros2-support', 'zstandard', 'rosbags'],
    zip_safe=True,
    maintainer='bacal developers',
    maintainer_email='bacal@example.org',
    description='Two-face accelerometer calibration method, recordings, replay and report, '
                'without ROS.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'bacal-replay = bacal_core.tools.replay:main',
            'bacal-report = bacal_core.tools.report:main',
            'bacal-design = bacal_core.tools.design:main',
            'bacal-info = bacal_core.tools.info:main',
        ],
    },
)
