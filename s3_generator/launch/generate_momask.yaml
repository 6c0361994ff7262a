# The generator node sampling from MoMask, and a client that sends one prompt and saves the
# candidates. Set the two paths to MoMask's released checkpoints folder and OpenAI's CLIP file
# (README, "MoMask backend"), then run: ./s3 launch s3_generator/launch/generate_momask.yaml
ready_timeout: 120
nodes:
  - name: generator
    package: s3_generator
    executable: generator
    parameters:
      backend: momask
      momask_checkpoints: /path/to/momask-codes/checkpoints
      momask_clip: /path/to/ViT-B-32.pt
      momask_device: cpu
  - name: prompt
    package: s3_generator
    executable: prompt
    parameters:
      text: "a person walks forward and waves with the right hand"
      num_candidates: 8
      out_dir: out/momask/candidates
      timeout: 600.0
