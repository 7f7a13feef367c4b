"""ftrc_core: installable by pip (editable, for scripts and tests) and by colcon.

The one compiled part, ``ftrc_core/_sums.c`` (the compiled path of
:mod:`ftrc_core.kernels`), is a plain C library loaded with ctypes; it is
built as an optional extension, so a machine without a C compiler still
installs the package and runs the numpy paths, which give the same bits.
Its flags keep IEEE arithmetic exact as written: no ``-ffast-math`` and no
contraction into fused multiply-adds.  The SHA-256 of the source is
compiled in, so that a library older than its source is noticed and not used.
"""

import hashlib
from pathlib import Path

from setuptools import Extension, find_packages, setup

PACKAGE = 'ftrc_core'
SUMS_SOURCE = f'{PACKAGE}/_sums.c'
SUMS_DIGEST = hashlib.sha256((Path(__file__).parent / SUMS_SOURCE).read_bytes()).hexdigest()

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={PACKAGE: ['_sums.c']},
    ext_modules=[Extension(f'{PACKAGE}._sums', sources=[SUMS_SOURCE], optional=True,
                           define_macros=[('FTRC_SUMS_DIGEST', f'"{SUMS_DIGEST}"')],
                           extra_compile_args=['-O3', '-ffp-contract=off', '-fno-fast-math'])],
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
    ],
    install_requires=['numpy', 'pyyaml'],
    zip_safe=False,
    maintainer='FTRC developers',
    maintainer_email='maintainers@users.noreply.github.com',
    description='ROS-free core of the FTRC protocol (Usevitch & Panagou, ACC 2020).',
    license='BSD-3-Clause',
    python_requires='>=3.12',
)
