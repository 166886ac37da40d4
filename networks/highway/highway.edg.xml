<?xml version="1.0" encoding="UTF-8"?>
<!-- Main line A-B-C-D at 13.89 m/s (50 km/h: an urban freeway in congestion, like NGSIM's
     I-80 and US-101); the ramp (30 km/h) joins as lane 0 of B_C, an acceleration lane of
     250 m that ends at C (the merge: the bottleneck and the accident hotspot). -->
<edges>
    <edge id="A_B" from="A" to="B" numLanes="2" speed="13.89" priority="3"/>
    <edge id="R_B" from="R" to="B" numLanes="1" speed="8.33" priority="1"/>
    <edge id="B_C" from="B" to="C" numLanes="3" speed="13.89" priority="3"/>
    <edge id="C_D" from="C" to="D" numLanes="2" speed="13.89" priority="3"/>
</edges>
