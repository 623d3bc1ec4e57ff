"""Small batched 3-D algebra shared by the analytical models.

* `spatial`: samples-first ((N, 3) vectors, (N, 3, 3) matrices): skew matrices, quaternions and
  rotation matrices (scalar-first unit quaternions, through `scipy.spatial.transform.Rotation`);
* `soa`: components-first ((3, ..., N)), the fast layout of the 3-RPS model.
"""
