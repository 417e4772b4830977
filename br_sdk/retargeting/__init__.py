"""Layer 4: human motion → robot motion, one pipeline (:func:`br_sdk.retargeting.pipeline.retarget`) over the IK
oracle, decoder inference, polish and contact-aware refinement. The CLI and the benchmarks call the pipeline.
"""
