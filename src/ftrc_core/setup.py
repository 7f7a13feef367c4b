"""ftrc_core: installable by pip (editable, for scripts and tests) and by colcon."""

from setuptools import find_packages, setup

PACKAGE = 'ftrc_core'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
    ],
    install_requires=['numpy', 'pyyaml'],
    zip_safe=True,
    maintainer='FTRC developers',
    maintainer_email='maintainers@users.noreply.github.com',
    description='ROS-free core of the FTRC protocol (Usevitch & Panagou, ACC 2020).',
    license='BSD-3-Clause',
    python_requires='>=3.12',
)
