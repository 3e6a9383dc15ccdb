"""Control laws of Folio & Cadenat (IROS 2008), eqs. (7)-(14).

This package holds the switching controller (visual servoing, rotative
potential-field avoidance, the risk parameters mu_coll and mu_occ). It takes
estimators through the :mod:`estimators` interface only.
"""
