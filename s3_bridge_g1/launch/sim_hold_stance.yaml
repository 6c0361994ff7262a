# The simulated G1 on its elastic band, and a commander holding the default stance over
# /lowcmd for a few seconds. Run: ./s3 launch s3_bridge_g1/launch/sim_hold_stance.yaml
ready_timeout: 60
nodes:
  - name: sim_g1
    package: s3_bridge_g1
    executable: sim_g1
    parameters:
      band: true
  - name: hold_stance
    package: s3_bridge_g1
    executable: hold_stance
    parameters:
      duration: 3.0
