"""Grasp quality (thesis 3.1.5, 3.2).

Matrices
    grasp_matrix, hand_jacobian      -- eq. 3.27-3.28 from contact constraint Jacobians
    grasp_matrix_from_contacts       -- textbook form from points, normals and centre
Indices
    isotropy_index (Q1, eq. 3.29), uniformity_index (Q2, eq. 3.30)
"""

from quality.grasp import grasp_matrix, grasp_matrix_from_contacts, hand_jacobian
from quality.measures import isotropy_index, uniformity_index

__all__ = ["grasp_matrix", "hand_jacobian", "grasp_matrix_from_contacts", "isotropy_index", "uniformity_index"]
