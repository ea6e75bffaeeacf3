from setuptools import find_packages, setup

package_name = 'bacal_ros'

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
    description='What every bacal node shares: main loop, parameters, QoS, topic names.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
)
