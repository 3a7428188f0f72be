"""controller: a body-conditioned imitation controller for ``bodies`` humanoids.

Sub-packages, lowest layer first (each imports only ``bodies`` and the layers before it):

  * ``controller.motion``: a motion file -> a ``Clip`` on our 24-joint skeleton at 30 Hz
    (formats BVH, ASF/AMC, AMASS, DeepMimic; retargeting, joint-limit projection, foot IK and
    contacts; the motion library with its train/test split and clip cache). No torch, no
    gymnasium.
  * ``controller.sim``: a clip and a body -> a Gymnasium environment (stable PD servos,
    residual force control, rewards, policy features, metrics, vectorised environments).
    No torch.
  * top-level modules, the frozen controller: ``policy`` (the networks and observation
    normaliser), ``checkpoint`` (the shipped controller, loaded to act) and ``rollouts``
    (whole-clip rollouts scored with the paper's metrics).
  * ``controller.train``: training (config, PPO, experience collection, the design
    distribution trained over, weight averaging, export of the shipped checkpoint).
"""
