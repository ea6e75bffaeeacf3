from glob import glob

from setuptools import find_packages, setup

package_name = 'bacal_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='bacal developers',
    maintainer_email='bacal@example.org',
    description='Launch files, configs and operator tools for bacal.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'activate = bacal_bringup.activate:main',
            'demo = bacal_bringup.demo:main',
            'echo = bacal_bringup.echo:main',
            'foxglove = bacal_bringup.foxglove_node:main',
            'face = bacal_bringup.face_node:main',
            'monitor = bacal_bringup.monitor:main',
            'run = bacal_bringup.runner:main',
            'set_face = bacal_bringup.set_face:main',
            'stand_view = bacal_bringup.stand_view_node:main',
        ],
    },
)
