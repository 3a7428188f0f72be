"""A motion file -> a ``Clip`` on our skeleton: readers (``formats``), retargeting, joint limits,
leg IK, contacts, the motion library and its clip cache. Imports ``bodies`` only; no torch, no
gymnasium."""
