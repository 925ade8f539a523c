"""EHA outer-loop controller: control laws, Sugeno fuzzy inference, FIS files, references.

The core modules (``laws``, ``fuzzy``, ``fis``, ``reference``) need only numpy and pyyaml;
``fis_view`` adds matplotlib and ``fuzzy_benchmark`` scikit-fuzzy. None imports rclpy.
"""
