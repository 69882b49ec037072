"""The simulated patient and leg: the patient's torque model, the continuous and sampled simulations and the
``SimulatedLeg`` plant.
"""
