"""RGB-D datasets (readers built on open3d image I/O) and the synthetic scene generator.

Modules: ``configs`` (structured configs), ``specs`` (plugin specs), ``base`` (the shared
reader machinery), one module per layout (``tum``, ``threedmatch``, ``replica``,
``scannet``, ``open3d_recon``, ``synthetic_dataset``), ``clicks`` (click files),
``synthetic`` (the generator), ``check`` (the checks behind ``ffusion check``) and
``fixtures`` (tiny datasets of every layout). See ``docs/datasets.md``.
"""
