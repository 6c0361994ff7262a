"""MoMask inference (Guo et al., CVPR 2024), loading the released HumanML3D checkpoints unchanged.

The stages, each in its own module, with the state-dict names of the official files:

* ``clip_text``: CLIP ViT-B/32 text features (open_clip, OpenAI's weights from a local file);
* ``length_estimator``: text feature -> distribution over motion lengths (in 4-frame tokens);
* ``mask_transformer``: text feature -> base-layer token ids by iterative masked decoding;
* ``residual_transformer``: base tokens -> the 5 residual quantizer layers;
* ``rvq``: the residual VQ-VAE whose decoder turns the 6 token layers into 263-d HumanML3D
  features;
* ``foot_ik``: MoMask's foot-contact fix and refit to its BVH template skeleton;
* ``checkpoints`` / ``options``: the official folder tree and its ``opt.txt`` files;
* ``pipeline``: all of it together, N samples as one batch (``MomaskPipeline``).

Facts (layer sizes, sampling defaults, file layout) come from research/momask.md, which read
EricGuo5513/momask-codes at commit 94a6636; this is our own implementation of that inference.
"""
