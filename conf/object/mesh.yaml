# Any mesh file: python -m cpp_rl.inspect object=mesh object.path=FILE [object.up_axis=+y]
# [object.scale=0.001] [object.roi.mode=view|bbox|mask|all] ...
name: mesh
source: mesh
description: "user mesh"
path: null
