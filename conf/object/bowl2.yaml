# Object 2 (YCB plate): SPONGE dataset, file plate_ycb.obj in the data directory
name: bowl2
source: sponge
description: "Object 2 (YCB plate), plate_ycb.obj"
up_axis: "+y"
