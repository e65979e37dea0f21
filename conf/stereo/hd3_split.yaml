# HD3 stereo with split foreground/background density decoders (the paper's Sec. III-B).
name: hd3_split
split: true
