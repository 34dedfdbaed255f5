"""Training on the analytic model: the batched numpy env, its Gymnasium/PettingZoo faces, trainers.

Only this package (and nothing the SUMO runtime needs) imports torch, and only inside the
trainer modules; ``env`` is pure numpy.
"""
