"""Training of the body-conditioned controller: config and stages, PPO, experience collection
on loky or Dask, the design distribution trained over, checkpoint averaging, export."""
