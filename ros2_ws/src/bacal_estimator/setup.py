from glob import glob

from setuptools import find_packages, setup

package_name = 'bacal_estimator'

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
    description='Two-face calibration method, estimator, recorder and replay.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'report = bacal_estimator.report_cli:main',
            'design = bacal_estimator.design_cli:main',
            'recorder = bacal_estimator.recorder_node:main',
            'play = bacal_estimator.play:main',
            'estimator = bacal_estimator.estimator_node:main',
            'replay = bacal_estimator.replay:main',
        ],
    },
)
