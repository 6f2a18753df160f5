"""``tum_desk``: a dense-labelled real benchmark on TUM RGB-D fr1/xyz (see :mod:`.dataset`)."""
