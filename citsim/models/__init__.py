"""Neural conditional predictors: CiT, its ablation variants, PiP and CS-LSTM, built from shared modules.

One concept per module: ``grid`` (social tensors), ``encoders`` (1D-CNN +
LSTM track encoder), ``social`` (convolutional social pooling), ``attention``
(the Interaction Cross Domain transform), ``fusion`` (the ego-centric FCN),
``decoder`` (maneuver heads and the Gaussian trajectory decoder),
``gaussian`` (the NLL), ``network`` (the configurable network), ``specs``
(the named models), ``batch`` (arrays to tensors), ``checkpoint`` (weights), ``traced`` (the
forward as a TorchScript trace, the predictor's path).
"""
