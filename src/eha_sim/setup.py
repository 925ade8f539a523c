"""Package eha_sim: Simulator of the EHA plant, encoder card and SMT-BD1 amplifier."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'eha_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/config/scenarios', glob('config/scenarios/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='eha developers',
    maintainer_email='eha@example.org',
    description='Simulator of the EHA: plant, batch runner, campaigns, bags, simulated graph.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'batch_benchmark = eha_sim.batch_benchmark:main',
            'experiment = eha_sim.campaign.experiment:main',
            'fidelity_check = eha_sim.campaign.fidelity_check:main',
            'graph = eha_sim.graph:main',
            'identify = eha_sim.campaign.identify:main',
            'plant = eha_sim.plant_node:main',
            'linear_model = eha_sim.campaign.linear_analysis:main',
            'calibrate = eha_sim.campaign.calibrate:main',
            'realtime_benchmark = eha_sim.realtime_benchmark:main',
            'robustness = eha_sim.campaign.robustness:main',
            'recorder = eha_sim.recorder_node:main',
            'replay = eha_sim.replay_node:main',
            'eha_bag = eha_sim.bags.tool:main',
        ],
    },
)
