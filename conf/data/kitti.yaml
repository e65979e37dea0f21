# A real KITTI object root (the directory holding training/, testing/ and ImageSets/{train,val}.txt;
# the test split is ImageSets/test.txt where it exists, else every image of testing/image_2).
# Set it per experiment: dvc exp run -S data=kitti -S data.root=/path/to/kitti/object -S profile=paper
name: kitti
root: ???
splits: [train, val, test]   # test: KITTI's testing/ frames (no labels), for test-server submissions
synth: {}
