<?xml version="1.0" encoding="UTF-8"?>
<!-- Straight two-lane urban freeway (x = chainage, m) with an on-ramp merging at B. -->
<nodes>
    <node id="A" x="0" y="0" type="priority"/>
    <node id="B" x="1050" y="0" type="priority"/>
    <node id="C" x="1300" y="0" type="priority"/>
    <node id="D" x="1800" y="0" type="priority"/>
    <node id="R" x="750" y="-60" type="priority"/>
</nodes>
