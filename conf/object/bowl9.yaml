# Object 9 (ShapeNet bowl f): SPONGE dataset, file bowl_f_shapenet.obj in the data directory
name: bowl9
source: sponge
description: "Object 9 (ShapeNet bowl f), bowl_f_shapenet.obj"
up_axis: "+y"
