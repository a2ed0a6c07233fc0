"""Camera pipeline of paper Section II: LoG, Harris, NCC matching, RANSAC homography, ego-motion, mosaic (layer L4)."""
