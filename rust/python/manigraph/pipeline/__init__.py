"""The main job: from simulated demonstrations to a manipulation graph, its oracle, policies and
their evaluation. :mod:`~manigraph.pipeline.learn` holds the learning steps,
:mod:`~manigraph.pipeline.stages` the resumable run folder that ``manigraph run`` writes.
"""
