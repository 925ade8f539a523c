"""The EHA plant: the nonlinear model, its friction laws and its linearisation."""
