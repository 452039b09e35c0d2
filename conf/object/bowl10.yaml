# Object 10 (ShapeNet plate a): SPONGE dataset, file plate_a_shapenet.obj in the data directory
name: bowl10
source: sponge
description: "Object 10 (ShapeNet plate a), plate_a_shapenet.obj"
up_axis: "+y"
