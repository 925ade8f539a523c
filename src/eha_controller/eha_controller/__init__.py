"""EHA outer-loop controller: control laws, fuzzy inference, FIS files, references.

The core modules (``laws``, ``fuzzy``, ``fis``, ``reference``) need only numpy and pyyaml;
``fis_view`` adds matplotlib and ``fuzzy_benchmark`` scikit-fuzzy (and pyfuzzylite, a test
dependency, when installed). None imports rclpy.
"""
