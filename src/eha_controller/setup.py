"""Package eha_controller: Position controllers of the EHA at 1 kHz."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'eha_controller'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
        ('share/' + package_name + '/config',
         glob('config/*.fis') + glob('config/*.yaml') + ['config/README.md']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='eha developers',
    maintainer_email='eha@example.org',
    description='Position controllers of the EHA at 1 kHz.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'controller = eha_controller.controller_node:main',
            'proportional = eha_controller.controller_node:main_proportional',
            'switched_gain = eha_controller.controller_node:main_switched_gain',
            'fuzzy = eha_controller.controller_node:main_fuzzy',
            'nonlinear_pi = eha_controller.controller_node:main_nonlinear_pi',
            'load_compensated = eha_controller.controller_node:main_load_compensated',
            'fis_view = eha_controller.fis_view:main',
            'fuzzy_benchmark = eha_controller.fuzzy_benchmark:main',
        ],
    },
)
