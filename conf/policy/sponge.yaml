name: sponge
