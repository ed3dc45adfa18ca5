"""The bundled hand URDFs (installed as ``hand_models.urdf``).

``two_finger_hand.urdf`` (thesis chapter 3, 13 DoF), ``two_finger_hand_95th.urdf``
(the same hand at 95th-percentile size) and ``full_hand.urdf`` (thesis chapter 6,
free wrist + 21 finger DoF). They are generated from the parameter files in
``hand_models/params`` by ``python -m hand_models.generate``; do not edit them by hand.
"""

from pathlib import Path

URDF_DIR = Path(__file__).resolve().parent


def urdf_path(file_name: str) -> Path:
    """Path of a bundled URDF file."""
    path = URDF_DIR / file_name
    if not path.is_file():
        available = sorted(p.name for p in URDF_DIR.glob("*.urdf"))
        raise FileNotFoundError(f"no bundled URDF {file_name!r}; available: {available}")
    return path
