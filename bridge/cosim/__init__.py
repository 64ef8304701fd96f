"""The co-simulation: the clock (:mod:`.clock`), a scenario (:mod:`.scenario`), the loop that steps
the traffic and the swarm in the documented order and turns footprints into detections
(:mod:`.sim`, :mod:`.sensors`), one run from set-up to a finished log (:mod:`.runner`) and the live
view in Foxglove (:mod:`.live`)."""
