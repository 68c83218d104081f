# Terrain properties for classifier_node's terrain/estimate (parameter properties_path) and
# `terrain replay --properties`: per terrain, the quantities a gait controller acts on. The estimate
# carries each one weighted by the filter's belief in each terrain, and the `unknown` row (the
# conservative values) while the terrain is unknown. Every class of the model needs a row; every row
# names the same properties; any names will do (core/properties.py).
#
# These are the simulated DyRET terrains with PLACEHOLDER values: an order of friction between a
# rubber foot and each surface, not measured on DyRET. Measure your robot's (a slip test per
# terrain) before a controller acts on them.
terrains:
  concrete: {friction: 0.8, speed_limit: 0.30}   # friction: Coulomb coefficient; speed_limit: m/s
  grass:    {friction: 0.5, speed_limit: 0.25}
  gravel:   {friction: 0.6, speed_limit: 0.20}
  mulch:    {friction: 0.5, speed_limit: 0.20}
  dirt:     {friction: 0.6, speed_limit: 0.25}
  sand:     {friction: 0.4, speed_limit: 0.15}
  unknown:  {friction: 0.3, speed_limit: 0.10}   # conservative: below every row
