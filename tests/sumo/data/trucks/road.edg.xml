<?xml version="1.0" encoding="UTF-8"?>
<!-- four single-lane edges; e2's limit (16.7 m/s) is below the paper's v_e -->
<edges>
    <edge id="e1" from="n0" to="n1" numLanes="1" speed="25"/>
    <edge id="e2" from="n1" to="n2" numLanes="1" speed="16.7"/>
    <edge id="e3" from="n2" to="n3" numLanes="1" speed="30"/>
    <edge id="e4" from="n3" to="n4" numLanes="1" speed="22"/>
</edges>
