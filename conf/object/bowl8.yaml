# Object 8 (ShapeNet bowl e): SPONGE dataset, file bowl_e_shapenet.obj in the data directory
name: bowl8
source: sponge
description: "Object 8 (ShapeNet bowl e), bowl_e_shapenet.obj"
up_axis: "+y"
