<?xml version="1.0" encoding="UTF-8"?>
<edges>
    <edge id="main" from="a" to="b" numLanes="1" speed="25"/>
</edges>
