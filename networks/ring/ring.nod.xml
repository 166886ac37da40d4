<?xml version="1.0" encoding="UTF-8"?>
<!-- Single-lane ring of 230 m (Sugiyama et al. 2008: 22 vehicles on 230 m), radius 35.04 m,
     two half-circle edges. -->
<nodes>
    <node id="E" x="35.038" y="0" type="priority"/>
    <node id="W" x="-35.038" y="0" type="priority"/>
</nodes>
