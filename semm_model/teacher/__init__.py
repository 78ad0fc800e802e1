"""The procedural teacher: seeded faces rendered under any expression and age (`procedural`, which composes
`constants`, `drives`, `elements`, `anatomy`, `skin`, `sampling` and `expressions`), the data the bundled model
trains on and what a generated identity is; its numbers fitted to the real sample live in `anatomy_fit.json`.
The runtime loads it only to render a generated identity (`identity._generated`)."""
