"""The robot side of PLBA: flood site, swarm, planning, regions, formations, mission loop.

The public surface, by module (import from the module; ``import sim`` itself loads
nothing heavy):

* :mod:`sim.site` — :func:`~sim.site.generate_site`, :class:`~sim.site.Site`,
  :class:`~sim.site.SiteBody`, :class:`~sim.site.SceneTile`, :data:`~sim.site.SCENE_TYPES`;
* :mod:`sim.mission` — :class:`~sim.mission.Mission` (paper Algorithm 1);
* :mod:`sim.records` — :class:`~sim.records.MissionConfig`,
  :class:`~sim.records.DecisionRecord`, :class:`~sim.records.SwarmSnapshot`,
  :class:`~sim.records.MissionMetrics`;
* :mod:`sim.protocols` — what the mission needs from the learner and from people;
* :mod:`sim.behaviour` — the preferred behaviour H and its ranges;
* :mod:`sim.descriptors` — place descriptors, the preference model's inputs;
* :mod:`sim.features` — swarm-state features (recorded for analysis), units and meanings;
* :mod:`sim.regions` — :func:`~sim.regions.largest_free_region` (IRIS in 2D);
* :mod:`sim.formations`, :mod:`sim.flocking`, :mod:`sim.planning` — the parts of
  the behaviour adjustment and flight;
* ``python -m sim.dataset`` and ``python -m sim.bench --json`` — command lines.
"""
