"""One reader per mocap format, each returning a ``SourceMotion`` for the retargeter: BVH
(``bvh``), CMU/HDM05 ASF/AMC (``asf_amc``), AMASS ``.npz`` (``amass``), DeepMimic JSON
(``deepmimic``)."""
