"""The estimator methods' names (``core.estimators.make_estimator``'s ``method``).

Their own module, free of any filter code, so that the parameter schema
(``estimation/params.py``) can name the choices without importing the filters and their
compiled kernels.
"""

METHODS = ("asr_upf", "sr_ukf", "asr_ukf", "imm_ukf")
