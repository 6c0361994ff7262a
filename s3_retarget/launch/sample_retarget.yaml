# Sample and retarget: the generator, the retargeter (both methods), and a client sending one
# prompt and saving candidates and references. Run: ./s3 launch s3_retarget/launch/sample_retarget.yaml
ready_timeout: 60
nodes:
  - name: generator
    package: s3_generator
    executable: generator
    parameters:
      backend: procedural
  - name: retargeter
    package: s3_retarget
    executable: retargeter
    parameters:
      retargeters: [direction, position]
  - name: prompt
    package: s3_generator
    executable: prompt
    parameters:
      text: "a person walks forward and waves with the right hand"
      num_candidates: 8
      references_per_candidate: 2
      out_dir: out/demo/candidates
      timeout: 120.0
