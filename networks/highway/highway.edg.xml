<?xml version="1.0" encoding="UTF-8"?>
<!-- Main line A-B-C-D at 27.78 m/s (100 km/h); the ramp joins as lane 0 of B_C, an
     acceleration lane of 250 m that ends at C (the merge: the accident hotspot). -->
<edges>
    <edge id="A_B" from="A" to="B" numLanes="3" speed="27.78" priority="3"/>
    <edge id="R_B" from="R" to="B" numLanes="1" speed="22.22" priority="1"/>
    <edge id="B_C" from="B" to="C" numLanes="4" speed="27.78" priority="3"/>
    <edge id="C_D" from="C" to="D" numLanes="3" speed="27.78" priority="3"/>
</edges>
