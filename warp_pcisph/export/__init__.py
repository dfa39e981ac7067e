"""Exporters of simulation frames.

* :mod:`warp_pcisph.export.usd`: streaming USD writer (:class:`~warp_pcisph.export.usd.UsdExporter`),
  output-path checks.
* :mod:`warp_pcisph.export.info`: read-back summary (``describe``, ``format_description``).
* :mod:`warp_pcisph.export.cache`: a finished cache read back frame by frame, meshed
  (``mesh_cache``) or packed into one file (``pack``).

Both import ``pxr`` (usd-core) only when used.
"""
