# Object 6 (ShapeNet bowl c): SPONGE dataset, file bowl_c_shapenet.obj in the data directory
name: bowl6
source: sponge
description: "Object 6 (ShapeNet bowl c), bowl_c_shapenet.obj"
up_axis: "+y"
