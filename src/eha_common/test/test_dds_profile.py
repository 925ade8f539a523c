"""Tests of the Fast DDS profile of scripts/env.sh: loopback UDP, no shared memory."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_share_directory

from eha_common.testing import domain_id

PROFILE = Path(get_package_share_directory('eha_common')) / 'config' / 'fastdds_localhost.xml'

# One process publishes to itself until a message arrives, then says whether Fast DDS mapped
# a shared-memory segment (/dev/shm/fastrtps_*) into it.
PROBE = r'''
import sys, time
import rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node('dds_profile_probe')
got = []
node.create_subscription(String, 'probe', got.append, 10)
pub = node.create_publisher(String, 'probe', 10)
end = time.monotonic() + 20.0
while not got and time.monotonic() < end:
    pub.publish(String(data='x'))
    rclpy.spin_once(node, timeout_sec=0.05)
maps = open('/proc/self/maps').read()
print('received' if got else 'nothing', 'shm' if '/dev/shm/fastrtps' in maps else 'no-shm')
'''


def _environment_without_a_choice() -> dict[str, str]:
    """This environment without a chosen profile or discovery range."""
    return {k: v for k, v in os.environ.items()
            if k not in ('FASTRTPS_DEFAULT_PROFILES_FILE', 'ROS_AUTOMATIC_DISCOVERY_RANGE')}


def _probe(**env: str) -> str:
    done = subprocess.run([sys.executable, '-c', PROBE], capture_output=True, text=True,
                          timeout=60, check=True,
                          env={**_environment_without_a_choice(),
                               'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp',
                               'ROS_DOMAIN_ID': str(domain_id()), **env})
    return done.stdout.strip()


def test_the_profile_delivers_over_loopback_without_shared_memory() -> None:
    assert _probe(FASTRTPS_DEFAULT_PROFILES_FILE=str(PROFILE),
                  ROS_AUTOMATIC_DISCOVERY_RANGE='SYSTEM_DEFAULT') == 'received no-shm'


def test_without_the_profile_a_localhost_graph_maps_shared_memory() -> None:
    # The reference: rmw_fastrtps's LOCALHOST range adds the shared-memory transport itself.
    assert _probe(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST') == 'received shm'


@pytest.mark.skipif(os.environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp') != 'rmw_fastrtps_cpp',
                    reason='the profile is for Fast DDS')
def test_scripts_env_selects_the_profile_when_nothing_is_chosen() -> None:
    root = Path(__file__).resolve().parents[3]
    out = subprocess.run(['bash', '-c', 'source scripts/env.sh >/dev/null; '
                          'echo "$ROS_AUTOMATIC_DISCOVERY_RANGE $FASTRTPS_DEFAULT_PROFILES_FILE"'],
                         cwd=root, env=_environment_without_a_choice(), capture_output=True,
                         text=True, check=True).stdout
    rng, profile = out.split()
    assert rng == 'SYSTEM_DEFAULT'
    assert Path(profile).read_bytes() == PROFILE.read_bytes()
