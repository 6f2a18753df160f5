"""Dense labels of real RGB-D sequences from a hand-labelled TSDF mesh (see :mod:`.generate`)."""
