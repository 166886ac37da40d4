<?xml version="1.0" encoding="UTF-8"?>
<!-- The ramp feeds the acceleration lane only; the acceleration lane (B_C_0) has no
     continuation, so ramp traffic must change lanes inside B_C. -->
<connections>
    <connection from="R_B" to="B_C" fromLane="0" toLane="0"/>
    <connection from="A_B" to="B_C" fromLane="0" toLane="1"/>
    <connection from="A_B" to="B_C" fromLane="1" toLane="2"/>
    <connection from="A_B" to="B_C" fromLane="2" toLane="3"/>
    <connection from="B_C" to="C_D" fromLane="1" toLane="0"/>
    <connection from="B_C" to="C_D" fromLane="2" toLane="1"/>
    <connection from="B_C" to="C_D" fromLane="3" toLane="2"/>
</connections>
