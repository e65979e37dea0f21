# Masks from per-pixel label maps (PNG, Cityscapes train ids) that any segmentation network wrote, one
# <frame id>.png per frame (stage masks_external), with the paper's cyclist rule (rider + bicycle).
name: external
store: data/derived/masks_external.zarr
run_segment: []
run_external: [external]    # the masks_external stage runs (foreach over this list)
external_dir: ${paths.synthetic_root}/training/semantic   # the synthetic world's semantic maps
rider_dilation: 5           # px, square kernel the rider masks are dilated by before the bicycle overlap test
min_area: 10                # px; smaller connected components are dropped
class_map:                  # Cityscapes class -> detection class (rider + bicycle -> Cyclist)
  person: Pedestrian
  car: Car
  truck: Truck
  bus: Truck
