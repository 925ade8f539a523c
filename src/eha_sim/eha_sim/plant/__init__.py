"""The EHA plant: the nonlinear model, its friction step and the linear model of appendix D."""
