"""Simulated servo-hydraulic actuator (RTHS benchmark plant), specimens, sensors, limits, node."""
