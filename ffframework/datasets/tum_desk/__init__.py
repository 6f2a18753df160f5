"""``tum_desk``: a dense-labelled real benchmark on TUM RGB-D freiburg1/xyz (see :mod:`.generate`)."""
