"""Sub-commands of the ``knowfn`` CLI (see :mod:`knowfn.cli`): the top floor.

The floors, bottom-up (``tests/test_layers.py`` checks them from the source):

1. knowfn's core — knowledge functions, rules, the tutor, reports, run folders
   (:mod:`knowfn.runs`) — imports nothing of ``agents`` or ``envs_*``;
2. ``agents`` sits on it and knows knowfn only through :mod:`knowfn.protocol` and the
   torch-free :mod:`knowfn.runs`;
3. these commands (with :mod:`knowfn.cli` and :mod:`knowfn.envs`, which finds env packages
   by name) sit on both: they are the only part of knowfn that may import ``agents`` or an
   env package, and they do it inside ``run()`` so that a command that needs no torch
   (``check``, ``report``, ``compare``) never imports it.
"""
