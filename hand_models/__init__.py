"""Hand models in director coordinates (thesis chapters 2 and 3).

Loading
    load_hand          -- a bundled hand or any URDF -> HandModel
    HandModelError     -- raised for URDFs that cannot be expressed (names the culprit)
The model
    HandModel          -- frozen model: Pinocchio model, coal geometry, bodies, joints,
                          M, and the CasADi functions Fd, P, Bt, g, G, V, joint_angles
    Body, Joint        -- the parts of a model
Objects and contact geometry
    Box, Cylinder, Sphere -- rigid objects in director coordinates with their surfaces
    digit_point, digit_surface_constraint, digit_surface_limits -- eq. 3.31-3.32
Generation
    generate.generate_urdf -- URDF text from a hand parameter file
"""

from hand_models.contact_geometry import digit_point, digit_surface_constraint, digit_surface_limits
from hand_models.loading import HandModelError, load_hand
from hand_models.model import Body, HandModel, Joint
from hand_models.objects import Box, Cylinder, Sphere

__all__ = [
    "load_hand", "HandModelError", "HandModel", "Body", "Joint",
    "Box", "Cylinder", "Sphere", "digit_point", "digit_surface_constraint", "digit_surface_limits",
]
