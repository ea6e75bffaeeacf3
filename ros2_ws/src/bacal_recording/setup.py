from glob import glob

from setuptools import find_packages, setup

package_name = 'bacal_recording'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='bacal developers',
    maintainer_email='bacal@example.org',
    description='Recorder and player nodes of bacal runs (rosbag2 directories, MCAP), and '
                'info on any rosbag2 recording.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'recorder = bacal_recording.recorder_node:main',
            'play = bacal_recording.play_node:main',
            'info = bacal_core.tools.info:main',
        ],
    },
)
