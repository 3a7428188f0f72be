"""A clip and a body -> the imitation environment (Gymnasium): stable PD servos, residual force
control, rewards, policy features, metrics, batched environments. Imports ``bodies`` and
``controller.motion``; no torch."""
