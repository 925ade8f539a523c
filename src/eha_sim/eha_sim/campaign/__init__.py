"""Campaigns: scenarios, experiments, analysis, the report, calibration and identification."""
