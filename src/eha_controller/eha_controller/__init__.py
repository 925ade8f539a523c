"""EHA outer-loop controller: control laws, fuzzy inference, FIS files, references, the tick.

The core modules (``laws``, ``fuzzy``, ``fis``, ``reference``, ``loop``, ``settings``,
``supervisor``) need only numpy, pyyaml and the rclpy-free ``eha_common.realtime``;
``fis_view`` adds matplotlib and ``fuzzy_benchmark`` scikit-fuzzy (and pyfuzzylite, a test
dependency, when installed). Only ``controller_node`` imports rclpy.
"""
