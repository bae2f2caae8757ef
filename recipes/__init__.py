"""The recipes, one script per method; installed with the package as ``eps_torchrl.recipes`` so the
reproduction grid (``eps-reproduce``) runs them from an installed package too."""
