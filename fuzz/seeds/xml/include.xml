<scene version="2.1.0">
    <include filename="other.xml"/>
    <bsdf type="diffuse" id="a">
        <include filename="tex.xml" name="reflectance"/>
    </bsdf>
    <path value="."/>
</scene>
