"""Package eha_amplifier: Driver of the Infranor SMT-BD1 servo amplifier over RS232."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'eha_amplifier'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
        ('share/' + package_name + '/config', glob('config/*.txt') + glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='eha developers',
    maintainer_email='eha@example.org',
    description='Driver of the Infranor SMT-BD1 servo amplifier over RS232.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'link_benchmark = eha_amplifier.link_benchmark:main',
            'amplifier = eha_amplifier.amplifier_node:main',
        ],
    },
)
