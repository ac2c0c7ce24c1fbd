"""The published data protocol's depth cut, shared by prep (egoflow.data_prep) and training and evaluation (egoflow).

HPLFlowNet (Gu et al. 2019) and the paper keep only the points nearer than this depth in both clouds. Every
other place takes it from here: the prep converters' settings and ``data.max_depth`` of the run schema
(egoflow.data.config), whose value a checkpoint stores and ``egoflow test`` reads back.
"""

MAX_DEPTH_M = 35.0
