"""The safety campaign (``geoavoid campaign``): random scenarios flown on the batch simulator.

``scenarios`` draws them (seeded per scenario, classed feasible / infeasible by design),
``runner`` flies them in parallel chunks of :func:`geoavoid_mav.sim.batch.run_batch` and judges each
outcome, ``report`` writes the JSON report. docs/campaign.md describes all three.
"""
