# Object 4 (ShapeNet bowl a): SPONGE dataset, file bowl_a_shapenet.obj in the data directory
name: bowl4
source: sponge
description: "Object 4 (ShapeNet bowl a), bowl_a_shapenet.obj"
up_axis: "+y"
