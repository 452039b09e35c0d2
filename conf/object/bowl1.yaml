# Object 1 (YCB bowl): SPONGE dataset, file bowl_ycb.obj in the data directory
name: bowl1
source: sponge
description: "Object 1 (YCB bowl), bowl_ycb.obj"
up_axis: "+y"
