# Object 7 (ShapeNet bowl d): SPONGE dataset, file bowl_d_shapenet.obj in the data directory
name: bowl7
source: sponge
description: "Object 7 (ShapeNet bowl d), bowl_d_shapenet.obj"
up_axis: "+y"
