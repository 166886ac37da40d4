<?xml version="1.0" encoding="UTF-8"?>
<!-- Main line A-B-C-D at 33.33 m/s (120 km/h); the on-ramp (80 km/h) joins as lane 0 of
     B_C, an acceleration lane of 300 m that ends at C (the merge: the bottleneck and the
     accident hotspot). -->
<edges>
    <edge id="A_B" from="A" to="B" numLanes="3" speed="33.33" priority="3"/>
    <edge id="R_B" from="R" to="B" numLanes="1" speed="22.22" priority="1"/>
    <edge id="B_C" from="B" to="C" numLanes="4" speed="33.33" priority="3"/>
    <edge id="C_D" from="C" to="D" numLanes="3" speed="33.33" priority="3"/>
</edges>
