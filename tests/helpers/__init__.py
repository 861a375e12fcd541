"""Helpers shared by several test modules (no tests here): `train` (smoke config, step runner),
`infer` (synthetic per-pixel predictions), `sim` (MuJoCo rest check), `losses` (loss fixtures),
`data` (small procedural stores)."""
