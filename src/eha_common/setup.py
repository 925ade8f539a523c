"""Package eha_common: node support every EHA node uses."""

from setuptools import find_packages, setup

package_name = 'eha_common'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', ['config/fastdds_localhost.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='eha developers',
    maintainer_email='eha@example.org',
    description='Node support every EHA node uses.',
    license='Apache-2.0',
    tests_require=['pytest'],
)
