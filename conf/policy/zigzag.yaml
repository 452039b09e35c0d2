name: zigzag
