<?xml version="1.0"?>
<!DOCTYPE scene [
  <!ENTITY v "3.0.0">
  <!ENTITY half "0.5">
  <!ENTITY col "&half;, &half;, &half;">
]>
<scene version="&v;">
    <bsdf type="diffuse" id="d"><rgb name="reflectance" value="&col;"/></bsdf>
    <shape type="sphere"><ref id="d"/><string name="s" value="a\$b &amp; &lt;c&gt; &#x41;"/></shape>
    <!-- comment --><![CDATA[ text ]]>
</scene>
