"""Grasp quality (thesis 3.1.5, 3.2; Roa & Suarez 2015 for the companions).

Matrices
    grasp_matrix, hand_jacobian        eq. 3.27-3.28 from contact constraint Jacobians
    grasp_matrix_from_contacts         textbook form from points, normals and centre
    hand_object_jacobian               H_O = (G G^T)^-1 G H (SynGrasp's HO)
Indices on G and H
    isotropy_index (Q1, eq. 3.29), uniformity_index (Q2, eq. 3.30), min_singular_value,
    distance_to_singular_configuration, manipulability_ellipsoid_volume,
    uniformity_of_transformation (SynGrasp's sigma_max/sigma_min of H_O)
Grasp wrench space (linearised friction cones)
    primitive_wrenches, ferrari_canny (L1, Linf), gws_volume, force_closure (LP),
    epsilon_of, force_closure_of (the same for any set of wrenches, e.g. planar),
    optimal_contact_forces (QP) -- LP and QP solved with ProxQP
"""

from quality.grasp import grasp_matrix, grasp_matrix_from_contacts, hand_jacobian
from quality.measures import (distance_to_singular_configuration, hand_object_jacobian, isotropy_index,
                              manipulability_ellipsoid_volume, min_singular_value, uniformity_index,
                              uniformity_of_transformation)
from quality.wrench_space import (ContactForces, cone_edges, epsilon_of, ferrari_canny, force_closure,
                                  force_closure_of, gws_volume, optimal_contact_forces, primitive_wrenches)

__all__ = ["grasp_matrix", "hand_jacobian", "grasp_matrix_from_contacts", "hand_object_jacobian",
           "isotropy_index", "uniformity_index", "min_singular_value", "distance_to_singular_configuration",
           "manipulability_ellipsoid_volume", "uniformity_of_transformation", "primitive_wrenches", "cone_edges",
           "ferrari_canny", "epsilon_of", "gws_volume", "force_closure", "force_closure_of", "optimal_contact_forces", "ContactForces"]
