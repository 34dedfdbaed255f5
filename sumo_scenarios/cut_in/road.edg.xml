<?xml version="1.0" encoding="UTF-8"?>
<edges>
    <edge id="road" from="west" to="east" numLanes="2" speed="25"/>
</edges>
