<?xml version="1.0" encoding="utf-8"?>
<!DOCTYPE scene [
  <!ELEMENT scene ANY>
  <!ATTLIST scene version CDATA "3.0.0">
]>
<scene version="3.0.0">
    <bsdf type="diffuse" id="d"><rgb name="reflectance" value="0.5, 0.5, 0.5"/></bsdf>
    <shape type="sphere"><ref id="d"/><string name="s" value="a\$b &amp; &lt;c&gt; &#x41; &#65;"/></shape>
    <!-- comment <bsdf> --><![CDATA[ <text> ]]><?pi ?>
</scene>
