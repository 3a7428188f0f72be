"""controller: motions, the imitation environment, the body-conditioned policy, PPO, metrics.

Imports ``bodies`` only. Its contents arrive with the motion-library and controller issues.
"""
