"""Interaction kernels: mutual information (KSG, histogram), L2 and longitudinal distance, eq. 3."""
