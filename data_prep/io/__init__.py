"""Readers and writers of the raw dataset formats (FlyingThings3D subset, KITTI Scene Flow 2015), one
module per format, and the file access they share (:mod:`.files`).

Every reader raises ``egoflow.data_prep.errors.DataFormatError`` naming the file and the problem; writers
refuse input their format cannot represent and write atomically.
"""
