# Object 5 (ShapeNet bowl b): SPONGE dataset, file bowl_b_shapenet.obj in the data directory
name: bowl5
source: sponge
description: "Object 5 (ShapeNet bowl b), bowl_b_shapenet.obj"
up_axis: "+y"
