"""Tuners: controller gains chosen by running the closed loop (`workbench.loop`) on a twin.

They sit above the controllers and the loop, and below the composition root that decides
which twin a run tunes on (`workbench.composition`).
"""
