"""Checks: 3D interference of the fabricated parts over the cycle: `interference` (the
stage: poses, broad phase, pairs), `pairs` (one pair's exact tests and certificates),
`report` (the results)."""
