"""modlearn-plugin-example: opponents that change lanes within a trial (``switch_lane``,
``block_facing``) and a MOSAIC-style soft-responsibility gate (``mosaic``)."""

__version__ = "0.1.0"
