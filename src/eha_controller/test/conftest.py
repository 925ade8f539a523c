from eha_common.testing import context  # noqa: F401
