<?xml version="1.0" encoding="UTF-8"?>
<!-- Single-lane ring of circumference about 270 m (radius 41.4 m), two half-circle edges. -->
<nodes>
    <node id="E" x="41.4" y="0" type="priority"/>
    <node id="W" x="-41.4" y="0" type="priority"/>
</nodes>
