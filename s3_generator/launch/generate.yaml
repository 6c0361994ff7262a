# The generator node and a client that sends one prompt and saves the candidates.
# Run: ./s3 launch s3_generator/launch/generate.yaml
ready_timeout: 60
nodes:
  - name: generator
    package: s3_generator
    executable: generator
    parameters:
      backend: procedural
      num_candidates: 8
  - name: prompt
    package: s3_generator
    executable: prompt
    parameters:
      text: "a person walks forward and waves with the right hand"
      num_candidates: 8
      out_dir: out/demo/candidates
