"""Fixtures of the eha_sim tests: an rclpy context per test (eha_common.testing)."""

from eha_common.testing import context  # noqa: F401
