"""``office_a``: dense labels of our own on SUN3D office-a (``../shared/data/sun3d-office-a``)."""
