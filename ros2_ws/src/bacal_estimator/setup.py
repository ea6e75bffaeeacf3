from setuptools import find_packages, setup

package_name = 'bacal_estimator'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='bacal developers',
    maintainer_email='bacal@example.org',
    description='The two-face estimator node and the ros2 run entry points of the tools.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'estimator = bacal_estimator.estimator_node:main',
            'replay = bacal_core.tools.replay:main',
            'report = bacal_core.tools.report:main',
            'design = bacal_core.tools.design:main',
        ],
    },
)
