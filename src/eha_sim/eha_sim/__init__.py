"""EHA simulation: nonlinear plant, linear model, SMT-BD1 emulator and batch runs."""
