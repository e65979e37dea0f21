# A real KITTI object root (the directory holding training/, testing/ and ImageSets/{train,val,test}.txt).
# Set it per experiment: dvc exp run -S data=kitti -S data.root=/path/to/kitti/object -S profile=paper
name: kitti
root: ???
splits: [train, val, test]   # test: KITTI's testing/ frames (no labels), for test-server submissions
synth: {}
