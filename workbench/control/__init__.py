"""Controllers: one interface (`workbench.control.base.Controller`), live and in replay.

Each module holds one controller of the papers as a pure algorithm: its frozen config, its
step, its internals. Which controller a run builds, with which model and tuned how, is the
composition root's table (`workbench.composition.controllers`); the tuners that run the closed
loop on a twin are `workbench.tuning`.
"""

from workbench.control.base import Controller, ControllerBase, Limits

__all__ = ["Controller", "ControllerBase", "Limits"]
