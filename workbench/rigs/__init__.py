"""Real rigs: PI's GCS 2.0 over pyserial (`gcs`), the plant it drives (`plant`), and a device
emulator on a pseudo-terminal (`emulator`) for trying every rig path without hardware."""

from workbench.rigs.plant import PREFIX, GcsPlant, is_rig

__all__ = ["GcsPlant", "PREFIX", "is_rig"]
