//! Dense SIFT, numerically the same as VLFeat's `vl_dsift` (flat window).
