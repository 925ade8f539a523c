"""EHA simulator: plant model, batch runner, campaigns, bags, and the simulated graph's nodes."""
