"""The networks: HPLFlowNet (non-rigid flow, :mod:`.hplflownet`), PoseNet (ego-motion, :mod:`.posenet`),
EgoFlowNet (both, K-step refinement, :mod:`.egoflow_net`, with ``build_model``); :mod:`.config` the widths."""
