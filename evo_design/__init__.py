"""evo_design: the design search (evaluator, CMA-ES, PPO design policy), the ``evo-design`` CLI
and reports. Imports ``bodies`` and ``controller``; nothing imports it."""
