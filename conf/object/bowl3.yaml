# Object 3 (ShapeNet bowl): SPONGE dataset, file bowl_shapenet.obj in the data directory
name: bowl3
source: sponge
description: "Object 3 (ShapeNet bowl), bowl_shapenet.obj"
up_axis: "+y"
